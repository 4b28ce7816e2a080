"""Put every colcon package source directory on sys.path, so core tests run without a build."""
import sys
from pathlib import Path

_SRC = Path(__file__).resolve().parents[1] / "ros2_ws" / "src"
for _pkg in sorted(_SRC.iterdir()) if _SRC.is_dir() else []:
    if _pkg.is_dir() and str(_pkg) not in sys.path:
        sys.path.insert(0, str(_pkg))
