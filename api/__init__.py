"""crdesign's HTTP API, web page and command line, over the worker and the engine."""
