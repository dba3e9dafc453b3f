"""The rig profiles shipped with the package, as data: ``forklift.yaml``,
``wheel_loader.yaml`` and the same rigs on an ECU team's DBC (``forklift_ecu``,
``forklift_fd``, ``wheel_loader_j1939``), the sensor and ADC types ``sensors.yaml``, the DBC
built from each profile (``NAME.dbc``, the ECU team's contract, regenerated with
``hil dbc --profile NAME -o profiles/NAME.dbc``), and the diagnostic descriptions a profile's
``diagnostics:`` names (``NAME_diag.yaml``, docs/diagnostics.md).

Data only, no code: installed as package data with ``pip install .`` and found by
hil.profiles, so a bare profile name (``--profile forklift``) works from any directory.
"""
