"""ECU tests on the bench: the pytest plugin (plugin), the bench a test drives (bench), YAML
scenarios (scenario). docs/ecu_tests.md."""
