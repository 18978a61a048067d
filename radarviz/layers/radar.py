"""Accumulated radar detections: points by doppler (default, radarviz.colors.DOPPLER_MAP) / one colour /
sensor / RCS / age / any per-detection field the recording carries (``RadarPoints.extras``: SNR,
variances, ...), doppler arrows, cut ones greyed.

Points are sized in screen pixels ("Point size (px)"): viser's point size is in world units, so the
layer turns the pixels into metres from the camera of the tab that moved last
(:func:`radarviz.layers.radar_inspect.world_point_size`) and follows its zoom; zoomed in, points stay
small and the boxes around them stay visible. A click on a detection (scene click, rig frame) shows its
RCS, doppler, sensor, age, provenance and any extra columns in the layer's "Detection" text and a
notification (:mod:`radarviz.layers.radar_inspect`)."""

from __future__ import annotations

import numpy as np

from radarviz import colors as palette
from radarviz.context import LayerContext
from radarviz.layers import colors
from radarviz.layers.base import Layer
from radarviz.layers.draw import update_points
from radarviz.layers.radar_inspect import detection_facts, facts_markdown, pick_detection, world_point_size

GROUND_CLEAR_M = 0.1  # lowest drawn height of a detection (m, rig frame); the ground texture is at 0.02
DEFAULT_PX = 5  # point size on the screen (CSS px)
RESIZE_STEP = 0.1  # the point size is resent when the wanted size moved by more than this share


class RadarLayer(Layer):
    name, title = "radar", "Radar points"
    color_modes = ("doppler", "plain", "sensor", "rcs", "age")
    default_visible = True

    @classmethod
    def modes_of(cls, sequence) -> tuple[str, ...]:
        """The built-in modes, then a recording's own per-detection fields (SNR, variances, ...)."""
        radar = getattr(sequence, "radar", None)
        return cls.color_modes + tuple(k for k in (getattr(radar, "extras", None) or {}) if k not in cls.color_modes)

    def __init__(self, app: LayerContext) -> None:
        self.color_modes = self.modes_of(app.pipeline.seq if app.pipeline is not None else None)
        self.extra_modes = self.color_modes[len(type(self).color_modes):]
        super().__init__(app)

    def build_gui(self, gui) -> None:
        self.gui_cut = gui.add_checkbox("Show cut detections (grey)", False)
        self.gui_arrows = gui.add_checkbox("Doppler arrows", False)
        self.gui_size = gui.add_slider("Point size (px)", 2, 16, 1, DEFAULT_PX,
                                       hint="on the screen, whatever the zoom (points never hide the boxes)")
        for h in (self.gui_cut, self.gui_arrows):
            h.on_update(lambda _e: self.changed())
        self.gui_size.on_update(lambda _e: self._resize(force=True))
        self.md_detection = gui.add_markdown("Click a detection to see its RCS, doppler, sensor, age.")
        self.world_size = world_point_size(DEFAULT_PX, 1.3, 140.0, 900.0)  # until a camera reports
        self._camera: tuple[float, float, float] | None = None  # (fov rad, distance m, height px) of the last tab
        self.picked: int | None = None  # index (into the frame's kept detections) of the last detection clicked
        self._shown_pts = None  # the RadarPoints drawn last (what a click is asked about)
        self.server.on_client_connect(self._follow_camera)
        self.scene.on_click()(self._on_click)
        self.n_drawn = 0
        self.n_cut_drawn = 0
        self.points = None
        self.arrows = None

    def inputs(self, r) -> tuple:
        return (r.radar_all, r.kept)

    def point_colors(self, r, pts) -> np.ndarray:
        mode = self.color_by
        if mode == "sensor":
            return colors.SENSOR_COLORS[pts.sensor % len(colors.SENSOR_COLORS)]
        if mode == "plain":
            return np.tile(np.array(palette.RADAR_PLAIN, np.uint8), (len(pts), 1))
        if mode == "doppler":
            return colors.colormap(pts.doppler_comp if r.params.config.accum.doppler == "comp" else pts.doppler,
                                   palette.DOPPLER_MAP, *palette.DOPPLER_RANGE_MS)
        if mode == "rcs":
            return colors.colormap(pts.rcs, "turbo", -60, 30)
        if mode in self.extra_modes:  # the frame's 5th..95th percentile; grey where a sensor lacks the field
            v = (pts.extras or {}).get(mode, np.full(len(pts), np.nan, np.float32))
            ok = np.isfinite(v)
            lo, hi = (np.percentile(v[ok], [5, 95]) if ok.any() else (0.0, 1.0))
            rgb = colors.colormap(np.where(ok, v, lo), "viridis", float(lo), float(hi) if hi > lo else float(lo) + 1)
            rgb[~ok] = colors.GREY
            return rgb
        age = pts.age if pts.age is not None else np.zeros(len(pts))
        return colors.colormap(age, "magma", r.params.config.accum.window_s, 0)

    # -- screen-sized points ------------------------------------------------------------------------
    def _follow_camera(self, client) -> None:
        client.camera.on_update(lambda cam: self._camera_moved(cam))
        self._camera_moved(client.camera)

    def _camera_moved(self, cam) -> None:
        try:
            dist = float(np.linalg.norm(np.subtract(cam.position, cam.look_at)))
            self._camera = (float(cam.fov), dist, float(cam.image_height))
        except Exception:  # a tab that is going away
            return
        self._resize()

    def _resize(self, force: bool = False) -> None:
        """The point size in metres for the wanted pixels at the last camera; a camera move resends it
        only when it changed by more than RESIZE_STEP (a drag reports many moves), the slider always."""
        fov, dist, h = self._camera if self._camera is not None else (1.3, 140.0, 900.0)
        size = world_point_size(float(self.gui_size.value), fov, dist, h)
        if not force and abs(size - self.world_size) <= RESIZE_STEP * self.world_size:
            return
        self.world_size = size
        if self.points is not None:
            self.points.point_size = size

    # -- asking a detection -------------------------------------------------------------------------
    def _on_click(self, ev) -> None:
        self.inspect_ray(ev.ray_origin, ev.ray_direction, getattr(ev, "client", None))

    def inspect_ray(self, origin, direction, client=None) -> int | None:
        """Show what is known of the detection a click ray (rig frame) points at; None on a miss."""
        pts = self._shown_pts
        if pts is None or not self.visible:
            return None
        i = pick_detection(pts.xyz, origin, direction, max(0.5, 0.6 * self.world_size))
        if i is None:
            return None
        names = [s.name for s in getattr(self.app.pipeline.seq, "sensors", [])]
        facts = detection_facts(pts, i, names)
        self.picked = i
        self.md_detection.content = facts_markdown(facts, i)
        if client is not None:
            try:
                client.add_notification(f"Radar detection {i}", " · ".join(f"{k}: {v}" for k, v in facts[1:9]),
                                        color="gray", auto_close_seconds=6.0)
            except Exception:
                pass
        return i

    def render(self, r) -> None:
        pts = r.radar
        self._shown_pts = pts
        xyz = pts.xyz.copy()
        # drawn on or above the ground texture (z = 0.02), so no raster layer ever hides a detection
        xyz[:, 2] = np.maximum(xyz[:, 2], GROUND_CLEAR_M)
        rgb = colors.fade(self.point_colors(r, pts), self.opacity)
        self.n_drawn = len(pts)
        self.n_cut_drawn = 0
        if self.gui_cut.value:
            cut = r.radar_all.select(~r.kept)
            self.n_cut_drawn = len(cut)
            cxyz = cut.xyz.copy()
            cxyz[:, 2] = np.maximum(cxyz[:, 2], GROUND_CLEAR_M)
            xyz = np.concatenate([xyz, cxyz])
            rgb = np.concatenate([rgb, np.tile(colors.fade(colors.GREY, self.opacity), (len(cut), 1))])
        if len(xyz) == 0:  # viser needs at least the shapes right; draw nothing visible
            xyz, rgb = np.zeros((1, 3), np.float32), np.full((1, 3), 255, np.uint8)
        self.points = update_points(self.scene, self.points, f"/{self.name}/points", xyz.astype(np.float32), rgb,
                                    point_size=self.world_size, point_shape="circle", precision="float32")
        if self.gui_arrows.value and len(pts):
            rng = np.linalg.norm(pts.xyz[:, :2], axis=1, keepdims=True)
            radial = pts.xyz[:, :2] / np.maximum(rng, 1e-6)
            v = pts.doppler_comp if r.params.config.accum.doppler == "comp" else pts.doppler
            tip = pts.xyz.copy()
            tip[:, :2] += radial * v[:, None] * 0.5  # 0.5 s of motion along the ray
            seg = np.stack([pts.xyz, tip], 1).astype(np.float32)
            self.arrows = self.scene.add_arrows(f"/{self.name}/arrows", seg, colors.fade(
                colors.colormap(v, palette.DOPPLER_MAP, *palette.DOPPLER_RANGE_MS), self.opacity), shaft_radius=0.05, head_radius=0.15,
                head_length=0.3)
        elif self.arrows is not None:
            self.arrows.remove()
            self.arrows = None

    @property
    def drawn_count(self) -> int:
        """Detections drawn in colour (after the cut) in the last draw."""
        return self.n_drawn
