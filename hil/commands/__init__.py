"""The ``hil`` sub-commands, one module each (run, ctl, controller, test, demo, contract,
dbc, replay, tables, sweep, calibrate, bench, export, uds): argument handling and printing
around the library function that does the work. Only the entry point (hil.cli) imports
them; a helper two commands or the plugin share lives below, in the library."""
