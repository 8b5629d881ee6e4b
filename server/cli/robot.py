"""``throwlab robot``: the reference robot bridge (:mod:`server.participants.bridge`)."""

from __future__ import annotations

import logging
import signal
from typing import Annotated

import typer


def robot(
    url: Annotated[str, typer.Option(help="The ThrowLab server, e.g. http://127.0.0.1:8000.")],
    token: Annotated[str, typer.Option(envvar="THROWLAB_ROBOT_TOKEN", show_default=False,
                                       help="The robot token (THROWLAB_ROBOT_TOKEN).")],
    wait: Annotated[float, typer.Option(min=0.1, max=60.0,
                                        help="Seconds one long-poll waits for a throw.")] = 20.0,
    max_throws: Annotated[int | None, typer.Option(min=1, help="Stop after this many throws "
                                                   "(default: run until interrupted).")] = None,
) -> None:
    """Execute the throws the server hands out in the PyBullet scene and report each landing.

    The reference a lab copies: replace ``execute_in_pybullet`` in
    server/participants/bridge.py with a call to the robot's controller.
    """
    from server.participants.bridge import Bridge

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # one line per throw is ours

    def interrupted(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    # SIGTERM stops as Ctrl-C does (a throw in hand is lost to its lease, and handed out again)
    signal.signal(signal.SIGTERM, interrupted)
    bridge = Bridge(url, token, wait=wait)
    try:
        bridge.run(max_throws)
    except KeyboardInterrupt:
        pass
    finally:
        bridge.close()
        typer.echo(f"{bridge.reported} throws executed and reported")
