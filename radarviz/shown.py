"""What each browser tab has actually shown, so that playback does not outrun the browser.

viser 1.1.1 tells the server nothing about rendering: a tab that renders slowly (software WebGL) is
sent frames faster than it can show them, and on a small machine the server's work for frames nobody
will see takes the CPU the browser needs (numbers in docs/app.md, "Measurements behind the design").
So each tab acknowledges what it has shown:

- a small script (run from an ``add_html`` element through ``<img onerror>``, as the keyboard
  shortcuts are, because viser inserts HTML without running ``<script>`` tags) watches the timeline
  marker; two animation frames after "Frame i / n" appears (the first renders the update, the
  second starts once that frame is on screen) it types ``i`` into a hidden text field, even when a
  newer frame has arrived meanwhile (a tab slower than the player still says what it has shown, in
  the order shown, and keeps being waited for);
- viser sends that like any GUI edit, and :class:`ShownTracker` records (tab, frame, time);
- the same field carries the panel tabs the page has selected (``"FRAME|TAB,TAB"``, polled every
  ``TABS_POLL_MS``): the app does not redraw panels in tabs no page shows (``App.draw``), and redraws
  them when a page selects their tab;
- the player (``App``) draws the next frame only when every tab that acknowledged anything in the
  last ``ACTIVE_S`` seconds is at most ``MAX_LAG`` drawn frames behind, or ``WAIT_S`` has passed.

A tab without the script (or hidden, or with the panel collapsed) stops acknowledging and is no
longer waited for after ``ACTIVE_S``: it can slow playback down, never stop it.

The viser client sends every GUI edit of a panel through one sender throttled to 50 ms that keeps
only the newest message: an acknowledgement typed just after a click would replace the click (a
Pause would be lost while playing). So the script never acknowledges within
``QUIET_MS`` of the user's last input event; it waits, and then sends only the newest frame.
"""

from __future__ import annotations

import threading
import time
from typing import Any, Callable

__all__ = ["ShownTracker", "FIELD_LABEL", "MAX_LAG", "WAIT_S", "ACTIVE_S", "TABS_POLL_MS"]

FIELD_LABEL = "radarviz-shown"
MAX_LAG = 2  # drawn frames a tab may be behind before the player waits
WAIT_S = 1.0  # longest wait for one frame
ACTIVE_S = 3.0  # a tab that acknowledged nothing for this long is not waited for
QUIET_MS = 150  # no acknowledgement this soon after a user input event (viser throttles at 50 ms)
TABS_POLL_MS = 250  # how often the page looks which tabs of the panel are selected

_SCRIPT = (
    "if(!window.__rvShown){window.__rvShown=1;var last=null,user=0,frame='',tabs='',sent='',LABEL='" + FIELD_LABEL
    + "';['pointerdown','pointerup','click','keydown','keyup','input','change','wheel'].forEach(function(t){"
    "document.addEventListener(t,function(e){if(e.isTrusted)user=performance.now();},true);});"
    "var field=function(){var l=[...document.querySelectorAll('label')].find(function(x){"
    "return x.textContent===LABEL;});if(!l)return null;var row=l;"
    "while(row&&!row.querySelector('input'))row=row.parentElement;"
    "if(!row)return null;row.style.display='none';return row.querySelector('input');};"
    "var flush=function(){var v=frame+'|'+tabs;if(v===sent)return;var w=user+" + str(QUIET_MS) + "-performance.now();"
    "if(w>0){setTimeout(flush,w);return;}var f=field();if(!f)return;sent=v;"
    "Object.getOwnPropertyDescriptor(HTMLInputElement.prototype,'value').set.call(f,v);"
    "f.dispatchEvent(new Event('input',{bubbles:true}));};"
    "var tabsNow=function(){return [...document.querySelectorAll('[role=tab][aria-selected=true]')]"
    ".map(function(t){return t.title||t.textContent.trim();}).join(',');};"
    "setInterval(function(){var t=tabsNow();if(t!==tabs){tabs=t;flush();}}," + str(TABS_POLL_MS) + ");"
    "new MutationObserver(function(){var m=document.body.textContent.match(/Frame (\\d+) \\/ \\d+/);"
    "if(!m||m[1]===last)return;last=m[1];var i=m[1];"
    "requestAnimationFrame(function(){requestAnimationFrame(function(){frame=i;flush();});});})"
    ".observe(document.body,{subtree:true,childList:true,characterData:true});field();}"
)
SCRIPT_HTML = '<img src="data:," style="display:none" onerror="' + _SCRIPT + '">'


class ShownTracker:
    """The last frame each tab (viser client id) has shown, and when it said so.

    With a ``server``, every tab that connects gets its own hidden field and script (viser's
    per-client GUI), so one tab's acknowledgements are never mixed with another's."""

    def __init__(self, server: Any = None, *, clock: Callable[[], float] = time.monotonic,
                 wait_s: float = WAIT_S, active_s: float = ACTIVE_S) -> None:
        self._clock = clock
        self.wait_s = wait_s  # longest wait for one frame (seconds)
        self.active_s = active_s  # a tab silent this long (seconds) is not waited for
        self._shown: dict[int, tuple[int, float]] = {}
        self._tabs: dict[int, frozenset[str]] = {}  # client id -> the panel tabs it has selected
        self._tab_cbs: list[Callable[[], None]] = []
        self._cond = threading.Condition()
        if server is not None:
            server.on_client_connect(self._attach)
            server.on_client_disconnect(lambda client: self.forget(client.client_id))

    def _attach(self, client: Any) -> None:
        field = client.gui.add_text(FIELD_LABEL, "")
        client.gui.add_html(SCRIPT_HTML)

        @field.on_update
        def _(_event: Any) -> None:
            frame, _, tabs = str(field.value).strip().partition("|")  # "FRAME|TAB,TAB" (the page script)
            if frame.isdigit():
                self.record(client.client_id, int(frame))
            if "|" in str(field.value):
                self.record_tabs(client.client_id, frozenset(t for t in tabs.split(",") if t))

    def record(self, client_id: int, frame: int) -> None:
        with self._cond:
            self._shown[client_id] = (frame, self._clock())
            self._cond.notify_all()

    def record_tabs(self, client_id: int, tabs: frozenset[str]) -> None:
        """The panel tabs a browser tab has selected; calls the ``on_tabs`` callbacks when that changed."""
        with self._cond:
            changed = self._tabs.get(client_id) != tabs
            self._tabs[client_id] = tabs
        if changed:
            self._tabs_changed()

    def on_tabs(self, cb: Callable[[], None]) -> None:
        """``cb()`` after any browser tab selected other panel tabs (or closed)."""
        self._tab_cbs.append(cb)

    def tabs_shown(self) -> frozenset[str] | None:
        """The panel tabs selected in any connected browser tab; None when no page has said (no page
        connected, a page without the script, or no tab found selected): then every panel counts as shown."""
        with self._cond:
            shown = frozenset().union(*self._tabs.values())
        return shown or None

    def forget(self, client_id: int) -> None:
        with self._cond:
            self._shown.pop(client_id, None)
            had_tabs = self._tabs.pop(client_id, None) is not None
            self._cond.notify_all()
        if had_tabs:
            self._tabs_changed()

    def _tabs_changed(self) -> None:
        for cb in list(self._tab_cbs):
            cb()

    def active(self) -> dict[int, int]:
        """{client id: last frame shown} of the tabs that acknowledged within ``active_s``."""
        now = self._clock()
        with self._cond:
            return {c: f for c, (f, t) in self._shown.items() if now - t <= self.active_s}

    def wait(self, caught_up: Callable[[int], bool], timeout: float | None = None) -> bool:
        """Block until ``caught_up(frame shown)`` holds for every active tab (True), or ``timeout``
        seconds (default ``wait_s``) passed (False). No active tab: True at once."""
        deadline = self._clock() + (self.wait_s if timeout is None else timeout)
        with self._cond:
            while True:
                now = self._clock()
                behind = [f for f, t in self._shown.values() if now - t <= self.active_s and not caught_up(f)]
                if not behind:
                    return True
                left = deadline - now
                if left <= 0:
                    return False
                self._cond.wait(min(left, 0.1))


def lag(played: list[int], shown: int) -> int:
    """How many frames of the play order ``played`` (oldest first, the newest drawn last) come after
    the last time ``shown`` was drawn; len(played) when it is not among them."""
    for k in range(len(played) - 1, -1, -1):
        if played[k] == shown:
            return len(played) - 1 - k
    return len(played)
