"""pytest's own pytester, for the tests of the hil pytest plugin (tests/test_ecu_plugin.py)."""

pytest_plugins = ["pytester"]
