"""The ECU contract: the DBC built from a profile (dbc), the precompiled frame codec
(codec), end-to-end protection (e2e), the one endpoint both ends of the bus use to receive
and send a frame (endpoint), bus load (busload)."""
