"""hhbus_common.kernels.call_tree / recompile_call_tree: numba's on-disk cache follows a function's own
file only; a caller cached before its callee's file changed keeps the old callee. The compiled loop's
staleness check (compiled_loop.DEPENDENCIES_KEY) hashes the files of its call tree, read from the code,
and recompiles that whole tree."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from hhbus_common.kernels import call_tree


def test_the_loops_call_tree_is_read_from_the_code_callees_first():
    from hhbus_analysis import compiled_loop as cl
    from hhbus_hst_ctrl import kernels as hst
    from hhbus_plant import hst_point
    from hhbus_plant.components import step_kernel, wilson
    from hhbus_plant.quasi_static_kernel import qs_step_kernel

    tree = call_tree(cl.kernel_plant_loop)
    assert tree[-1] is cl.kernel_plant_loop
    for callee in (qs_step_kernel, hst_point.evaluate_point, wilson.torque_loss, hst.valve_mode_select,
                   hst.strategy_command, cl._controllers_step):
        assert callee in tree, callee
    assert step_kernel._plant_step in call_tree(cl.closed_loop_kernel)
    position = {id(d): i for i, d in enumerate(tree)}
    for d in tree:   # every function after the ones it calls
        assert all(position[id(c)] < position[id(d)] for c in call_tree(d)[:-1]), d
    # the staleness key covers the file of every function the loops call (hst_point was missing from the
    # hand-kept list before: a change there left the quasi-static loop's cached machine code stale)
    modules = {d.py_func.__module__ for loop in (cl.closed_loop_kernel, cl.kernel_plant_loop) for d in call_tree(loop)}
    assert modules <= set(cl.DEPENDENCY_MODULES) and "hhbus_plant.hst_point" in modules


CALLEE = "from numba import njit\n\n\n@njit(cache=True)\ndef value():\n    return {value}\n"
CALLER = textwrap.dedent("""\
    import sys
    from numba import njit
    import callee_module

    @njit(cache=True)
    def outer():
        return callee_module.value() + 1000
    """)
PROGRAM = textwrap.dedent("""\
    import sys
    from hhbus_common.kernels import recompile_call_tree
    import caller_module
    first = caller_module.outer()
    if sys.argv[1] == "recompile":
        recompile_call_tree(caller_module.outer)
    print(first, caller_module.outer())
    """)


def _run(tmp_path, mode: str) -> list[int]:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"),
               PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    env.pop("NUMBA_DISABLE_JIT", None)
    r = subprocess.run([sys.executable, str(tmp_path / "program.py"), mode], capture_output=True, text=True,
                       env=env, timeout=300)
    assert r.returncode == 0, r.stderr
    return [int(x) for x in r.stdout.split()]


def test_a_callee_changed_in_its_own_file_is_stale_in_the_callers_cache_until_the_tree_recompiles(tmp_path):
    (tmp_path / "callee_module.py").write_text(CALLEE.format(value=1))
    (tmp_path / "caller_module.py").write_text(CALLER)
    (tmp_path / "program.py").write_text(PROGRAM)
    assert _run(tmp_path, "plain") == [1001, 1001]      # compiled and cached
    (tmp_path / "callee_module.py").write_text(CALLEE.format(value=2) + "# changed\n")
    assert _run(tmp_path, "plain") == [1001, 1001]      # numba's cache: the caller keeps the old callee
    assert _run(tmp_path, "recompile") == [1001, 1002]  # the whole call tree recompiled
    assert _run(tmp_path, "plain") == [1002, 1002]      # and cached so
