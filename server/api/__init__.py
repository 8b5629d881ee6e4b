"""HTTP routes: thin wrappers over :mod:`server.protocol` and :mod:`server.throws`."""
