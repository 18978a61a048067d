"""Timeline: frame slider, play / pause, speed, step buttons and the time shown.

The markdown line "Frame i / n" is also the marker browser tests and ``radarviz bench app`` wait for:
it changes in the same atomic update as the scene.
"""

from __future__ import annotations

from radarviz.panels import set_content


class TimelinePanel:
    def __init__(self, app) -> None:
        self.app = app
        gui = app.server.gui
        n = len(app.pipeline)
        self.n = n
        with gui.add_folder("Timeline"):
            self.gui_marker = gui.add_markdown(self._marker_text(0, float(app.pipeline.seq.times[0])))
            self.gui_frame = gui.add_slider("Frame", 0, max(n - 1, 1), 1, 0)
            self.gui_buttons = gui.add_button_group("Playback", ("◀ Step", "Play", "Pause", "Step ▶"))
            self.gui_speed = gui.add_dropdown("Speed", ("0.25x", "0.5x", "1x", "2x", "4x"), initial_value="1x")
            self.gui_fps = gui.add_markdown("")

        @self.gui_frame.on_update
        def _(_e) -> None:
            app.set_frame(int(self.gui_frame.value), from_gui=True)

        @self.gui_buttons.on_click
        def _(e) -> None:
            v = self.gui_buttons.value
            if v == "Play":
                app.set_playing(True, self.speed)
            elif v == "Pause":
                app.set_playing(False)
            elif v == "◀ Step":
                app.set_playing(False)
                app.set_frame(app.frame - 1)
            else:
                app.set_playing(False)
                app.set_frame(app.frame + 1)

        @self.gui_speed.on_update
        def _(_e) -> None:
            if app.playing:
                app.set_playing(True, self.speed)

    @property
    def speed(self) -> float:
        return float(self.gui_speed.value.rstrip("x"))

    def _marker_text(self, i: int, t: float, p_occ: float | None = None) -> str:
        tail = "" if p_occ is None else f" · p_occ {p_occ:.2f}"
        return f"**Frame {i} / {self.n - 1}** · t = {t:.2f} s{tail}"

    def show_frame(self, i: int) -> None:
        if int(self.gui_frame.value) != i:
            self.gui_frame.value = i

    def update(self, r) -> None:
        set_content(self.gui_marker, self._marker_text(r.index, r.t - float(self.app.pipeline.seq.times[0]),
                                                          r.params.config.model.p_occ))
        times = self.app.play_times[-11:]
        if self.app.playing and len(times) >= 2:
            set_content(self.gui_fps, f"playing at {(len(times) - 1) / (times[-1] - times[0]):.1f} fps")
        elif not self.app.playing:
            set_content(self.gui_fps, "")
