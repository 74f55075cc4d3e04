"""dm_control's own suite tests (its ``suite/suite_test.py``), pointed at this suite.

The file is read from the installed dm_control and run with one change, its import
``from dm_control import suite`` made ``from vaisdc_mj.sim import suite``: every check
dm_control runs on its own tasks (specs, bounds per actuator, determinism, reward
visualisation, environment kwargs, observations) runs on ours.
"""

from pathlib import Path

import vaisdc_mj.sim  # noqa: F401  (the off-screen GL backend, before dm_control picks one)

import dm_control.suite  # isort: skip

_SRC = Path(dm_control.suite.__file__).with_name("suite_test.py").read_text()
_IMPORT = "from dm_control import suite\n"
assert _SRC.count(_IMPORT) == 1, "dm_control's suite_test.py no longer imports the suite so"
_NS: dict = {"__name__": "dm_control_suite_test_on_vaisdc"}
exec(
    compile(_SRC.replace(_IMPORT, "from vaisdc_mj.sim import suite\n"), "suite_test.py", "exec"),
    _NS,
)

SuiteTest = _NS["SuiteTest"]  # collected by pytest (a unittest.TestCase)


def test_it_runs_on_our_tasks():
    from vaisdc_mj.sim import suite

    assert _NS["suite"] is suite and _NS["_DOMAINS_AND_TASKS"]
    assert {d["domain"] for d in _NS["_DOMAINS_AND_TASKS"]} == {"soft_tool"}
