"""ThrowLab's tests. What they share besides fixtures is in :mod:`tests.utils`, imported by its
full name (``from tests.utils.server import prepare``), so any selection of test folders collects in
any order."""
