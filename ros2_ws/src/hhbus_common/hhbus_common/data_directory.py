"""The data directory: where the parameter YAMLs, both fuzzy systems and the optimal map live.

One object, resolved once (by the CLI from ``--maps DIR``, by a node from its ``maps_dir``
parameter) and handed to everything that reads data: the parameters (hhbus_plant.params), the
driver's fuzzy system (hhbus_driver.driver), the controller's fuzzy system and the optimal map
(hhbus_hst_ctrl.strategies), the electric comparison bus (hhbus_plant.electric_drive). It only
knows paths; loading stays with the package that owns the format. The default is the
repository's ``maps/`` ($HHBUS_MAPS_DIR overrides); outside a checkout (an install tree, moved
anywhere) it is ``share/hhbus_plant/maps`` of the install tree (``share_directory``).
"""
from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

from hhbus_common.errors import ParameterError

PARAMETER_FILES = ("vehicle.yaml", "hydrostatic_transmission.yaml", "emotor.yaml")
DYNAMICS_FILE = "dynamics.yaml"  # the dynamic plant (plant model, line, servos, sensors); not in the map's provenance
ELECTRIC_DRIVE_FILE = "electric_drive.yaml"
DRIVER_FIS_FILE = "driver.fis"
DRIVER_THESIS_FIS_FILE = "driver_thesis.fis"  # fig 7.11's rules alone (make_driver(variant="thesis"))
CONTROLLER_FIS_FILE = "hst_controller.fis"
OPTIMAL_MAP_FILE = "optimal_map.npz"  # with its .json sidecar; built by `./hhbus maps build`
#: what must be there before anything runs (the map is checked, with its provenance, on loading)
INPUT_FILES = PARAMETER_FILES + (DYNAMICS_FILE, ELECTRIC_DRIVE_FILE, DRIVER_FIS_FILE, CONTROLLER_FIS_FILE)
ENV_VARIABLE = "HHBUS_MAPS_DIR"


#: the package whose install tree holds the data directory (share/hhbus_plant/maps, setup.py data_files)
DATA_PACKAGE = "hhbus_plant"


def share_directory(package: str) -> Path | None:
    """``share/<package>`` of the install tree this module was installed into (colcon's isolated
    layout ``<install>/<package>/share/<package>`` or a merged ``<install>/share/<package>``),
    else of the first prefix on $AMENT_PREFIX_PATH that has it; None when none has. Found from
    this file's own location first, so an install tree that was moved still finds its share/."""
    here = Path(__file__).resolve()
    prefixes = [p for parent in here.parents for p in (parent, parent / package)]
    prefixes += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    for prefix in prefixes:
        share = prefix / "share" / package
        if (share / "package.xml").is_file():
            return share
    return None


@functools.lru_cache(maxsize=1)
def _repository_maps() -> Path:
    """The repository's maps/ (a source checkout), else share/hhbus_plant/maps of an install tree."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "maps" / PARAMETER_FILES[0]).is_file():
            return parent / "maps"
    share = share_directory(DATA_PACKAGE)
    if share is not None and (share / "maps" / PARAMETER_FILES[0]).is_file():
        return share / "maps"
    raise ParameterError(f"cannot find the maps/ directory with {PARAMETER_FILES[0]} above {here} "
                         f"nor share/{DATA_PACKAGE}/maps in an install tree; set {ENV_VARIABLE} or pass --maps DIR")


def default_root() -> Path:
    """The default data directory: $HHBUS_MAPS_DIR, else the repository's maps/."""
    env = os.environ.get(ENV_VARIABLE)
    return Path(env) if env else _repository_maps()


def _file(name: str) -> property:
    """A path of the directory, as a read-only attribute."""
    return property(lambda self: self.root / name, doc=f"<root>/{name}")


@dataclass(frozen=True)
class DataDirectory:
    """The paths of one data directory (see the module docstring)."""

    root: Path

    @classmethod
    def resolve(cls, directory: str | os.PathLike | DataDirectory | None = None,
                check: bool = True) -> DataDirectory:
        """``directory`` ("" or None: the default) as a DataDirectory; with ``check`` the directory
        must exist and hold every input file (ParameterError naming the first missing one)."""
        if isinstance(directory, DataDirectory):
            data = directory
        else:
            data = cls(Path(directory) if directory not in (None, "") else default_root())
        if check:
            data.check()
        return data

    def check(self) -> None:
        if not self.root.is_dir():
            raise ParameterError(f"{self.root}: data directory not found (--maps DIR: the directory with "
                                 f"{', '.join(INPUT_FILES)})")
        for name in INPUT_FILES:
            if not (self.root / name).is_file():
                raise ParameterError(f"{self.root / name}: file not found in the data directory {self.root}")

    @property
    def parameter_files(self) -> tuple[Path, ...]:
        return tuple(self.root / name for name in PARAMETER_FILES)

    dynamics = _file(DYNAMICS_FILE)
    electric_drive = _file(ELECTRIC_DRIVE_FILE)
    driver_fis = _file(DRIVER_FIS_FILE)
    driver_thesis_fis = _file(DRIVER_THESIS_FIS_FILE)
    controller_fis = _file(CONTROLLER_FIS_FILE)
    optimal_map = _file(OPTIMAL_MAP_FILE)

    def __str__(self) -> str:
        return str(self.root)

    def __fspath__(self) -> str:
        return str(self.root)
