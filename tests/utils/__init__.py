"""What the tests share besides their fixtures (the ``conftest.py`` files), imported by full name:

- :mod:`tests.utils.databases`: the database backends every database test runs on
- :mod:`tests.utils.server`: a migrated database, the scripted engine, the participant's requests
- :mod:`tests.utils.live`: a server in a subprocess (uvicorn), its tokens
- :mod:`tests.utils.robot`: a robot-bridge study and its client
- :mod:`tests.utils.durability`: the consistency checks after a kill or an outage
- :mod:`tests.utils.admin`: the experimenter's client, studies and a participant's run
- :mod:`tests.utils.browser`: the Chromium of the browser tests, a live server, the page's steps
- :mod:`tests.utils.axe`: the accessibility check (axe-core)
- :mod:`tests.utils.view_pixels`: the pixel rule for "the throw view is complete"
"""
