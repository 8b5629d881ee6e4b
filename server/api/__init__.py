"""HTTP routes: thin wrappers over :mod:`server.participants.protocol`,
:mod:`server.participants.throws` and the experimenter's modules; :mod:`server.api.deps` holds the
FastAPI dependencies."""
