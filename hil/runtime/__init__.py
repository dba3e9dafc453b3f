"""The real-time path: a run's specification (spec) and its parts built in order (run, also
``hil run``), the paced loop (loop), the buses (bus) and their I/O threads (busio), the
bridge and its port (bridge), the control path (control), its console summary (report), and
the player that puts recorded frames back on a bus (player)."""
