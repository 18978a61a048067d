"""The app's web server: a guarded viser server (token, Origin check; radarviz.webguard), the look
of its page (docked panel, top-down camera, no shadows) and the page shown when a session cannot be."""

from __future__ import annotations

import logging

import viser

from core.errors import DataError
from radarviz.panels.views import DEFAULT_RANGE_M, topdown_camera
from radarviz.webguard import (
    Guard,
    check_bind,
    check_token,
    guarded_server,
    is_loopback,
    new_token,
    public_host,
    url_host,
)

__all__ = ["TOPDOWN_CAMERA", "choose_token", "open_server", "page_url", "setup_page", "show_problem", "tell_on_connect"]

log = logging.getLogger("radarviz.app")

# (position, look_at, up): straight down from 140 m, the front (+x) facing up on the screen
TOPDOWN_CAMERA = topdown_camera(DEFAULT_RANGE_M)


def choose_token(token: str | bool, host: str) -> str | None:
    """True: a new secret; a string: that secret (checked); False: none, which only a loopback host allows."""
    if token is True:
        return new_token()
    if token is False:
        if not is_loopback(host):
            raise DataError(f"--no-token: only with a loopback --host (127.0.0.1, localhost, ::1); {host!r} "
                            "is reachable from other machines")
        return None
    return check_token(str(token), "token")


def open_server(host: str, port: int, token: str | bool, *, verbose: bool = False
                ) -> tuple[viser.ViserServer, Guard, str | None]:
    """(server, guard, token) bound to ``host:port`` and set up for the app's page. DataError for a bad
    or busy host / port, or a token that is not allowed there."""
    secret = choose_token(token, host)
    check_bind(host, port)  # DataError before viser, whose loop would hang or wander off the port
    guard = Guard(bound=host, token=secret)
    server = guarded_server(host, port, guard, verbose=verbose)
    if port != 0 and server.get_port() != port:  # taken between check_bind and viser's bind
        server.stop()
        raise DataError(f"--port {port}: already in use on {host} (another server?); choose another port, "
                        "or --port 0 for any free one")
    setup_page(server)
    return server, guard, secret


def setup_page(server: viser.ViserServer) -> None:
    """The page's look for every tab: theme, docked panel, lights and the top-down start camera."""
    server.gui.configure_theme(control_width="large", dark_mode=False, show_logo=False)
    # docked, not floating over the scene: nothing is hidden under the panel, and the 3D canvas is
    # only the rest of the window (software WebGL pays for every canvas pixel on every frame)
    server.gui.main_panel.dock_right()
    # a bird's-eye view needs no shadow maps; they cost a second scene pass in software WebGL
    server.scene.configure_default_lights(True, cast_shadow=False)
    pos, look, up = TOPDOWN_CAMERA
    server.initial_camera.position = pos
    server.initial_camera.look_at = look
    server.initial_camera.up = up


def show_problem(server: viser.ViserServer, message: str) -> viser.GuiMarkdownHandle:
    """The page of a session that cannot be shown: what is wrong and how to fix it (also as a
    notification in every tab that connects). Returns the handle of the message."""
    gui = server.gui
    gui.add_markdown("## radarviz: this session cannot be shown")
    handle = gui.add_markdown(f"**{message}**")
    gui.add_markdown("Fix the session's `session.toml` (or restore the data) and restart "
                     "`radarviz serve --session DIR`.")

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        client.add_notification("Session data missing", message, color="red", auto_close_seconds=None)

    return handle


def page_url(host: str, port: int, token: str | None) -> str:
    """The page's URL with this start's token: for an every-interface bind, this machine's address
    on its default route (what other machines can reach), not 127.0.0.1."""
    base = f"http://{url_host(public_host(host))}:{port}/"
    return base + (f"?token={token}" if token else "")


def recording_info(seq: object) -> list[tuple[str, str]]:
    """What a recording's reader assumed (static ego, identity extrinsic, frame rate) and dropped, as one
    (title, body) for :func:`tell_on_connect`'s ``info`` (none for a source that says nothing)."""
    told = [str(n) for n in getattr(seq, "notices", [])]
    return [("Read from the recording", "\n".join(told))] if told else []


def tell_on_connect(server: viser.ViserServer, notices: list[tuple[str, str]],
                    info: list[tuple[str, str]] | None = None) -> None:
    """Log each (title, body) and show it, until closed, in every tab that connects: ``notices`` (problems)
    in red, ``info`` (what a reader assumed, not an error) in blue."""
    for title, body in notices:
        log.warning("%s: %s", title, body)
    for title, body in info or []:
        log.info("%s: %s", title, body)

    @server.on_client_connect
    def _(client: viser.ClientHandle) -> None:
        for title, body in notices:
            client.add_notification(title, body, color="red", auto_close_seconds=None)
        for title, body in info or []:
            client.add_notification(title, body, color="blue", auto_close_seconds=None)
