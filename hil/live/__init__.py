"""The live view of a running bench (``hil run --live``): feed, server process, parameters,
the Foxglove layout and the page (docs/live.md)."""
