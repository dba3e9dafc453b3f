"""The ``hil`` sub-commands, one module each (demo, replay, bench, tables, sweep, calibrate):
argument handling and printing around the library function that does the work."""
