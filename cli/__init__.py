"""The flatcell command line: an app on top of the core package, like the worker and the API."""
