"""File formats: the MCAP log (mcap_log, mcap_writer, mcap_records, mcap_read), sessions (session, session_csv,
session_mcap, cantrace) and ``hil.io.sessions.load_session``, which picks the loader by
suffix.

This package's ``__init__`` imports nothing: ``python -m hil.io.mcap_read`` and the logger's
``python -m hil.io.mcap_log --writer`` run a module of this package as ``__main__``, and a
package that imported the loaders would import that module a second time first."""
