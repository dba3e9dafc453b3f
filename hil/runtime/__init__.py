"""The real-time path: the paced loop (loop), the buses (bus) and their I/O threads
(busio), the bridge (bridge), ``hil run`` (run) and its console summary (report), and the
player that puts recorded frames back on a bus (player)."""
