"""pytest's own pytester, for the tests of the hil pytest plugin (tests/test_ecu_plugin.py)."""

pytest_plugins = ["pytester"]


import pytest  # noqa: E402


@pytest.fixture(scope="session")
def lift_fmu(tmp_path_factory):
    """The lab's lift FMU (tests/fmu_lift/), compiled once per session with the system's C
    compiler: the path of lift.fmu, beside its profile lift.yaml (tests/fmu_helpers.py)."""
    from fmu_helpers import build_lift
    return build_lift(tmp_path_factory.mktemp("lift_fmu"))
