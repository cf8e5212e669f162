"""The 3-D scene: the head (from its URDF), the target ball and its gizmo, the perception's
estimate, the virtual links coloured by pixel error, the camera frustums, and the compare
head. Posed from the session's snapshot by the ui thread."""

from __future__ import annotations

import math

import numpy as np
import viser
import viser.transforms as vtf

from web.head_scene import HeadScene, Urdf
from web.inputs import Gate
from web.session import Session, View
from web.settings import WORKSPACE


def error_colour(err_px: float) -> tuple[int, int, int]:
    """Green (0 px) → yellow (10 px) → red (≥ 30 px); magenta when the target is not seen."""
    if not math.isfinite(err_px):
        return (220, 0, 220)
    if err_px <= 10.0:
        a = err_px / 10.0
        return (int(40 + 215 * a), 200, 40)
    a = min((err_px - 10.0) / 20.0, 1.0)
    return (255, int(200 * (1 - a)), 40)


class Scene(View):
    """The scene nodes of one viser server, kept in step with ``session``.

    Args:
        server: the viser server.
        session: what is shown.
        gate: runs the gizmo's drags through the session's setter (see :class:`Gate`).
    """

    def __init__(self, server: viser.ViserServer, session: Session, gate: Gate) -> None:
        self.server = server
        self.session = session
        sc = server.scene
        r = self.target_now()
        sc.add_grid("/grid", width=4.0, height=4.0, cell_size=0.25, position=(1.0, 0.0, 0.0))
        self.target_ball = sc.add_icosphere("/target", radius=0.03, color=(230, 20, 20),
                                            position=tuple(r))
        self.estimate_ball = sc.add_icosphere("/estimate", radius=0.018, color=(255, 160, 0),
                                              opacity=0.6, position=tuple(r))
        self.gizmo = sc.add_transform_controls(
            "/target_gizmo", scale=0.25, disable_rotations=True, depth_test=False,
            position=tuple(r),
            translation_limits=tuple(map(tuple, WORKSPACE)))  # type: ignore[arg-type]

        @self.gizmo.on_update
        def _(event) -> None:
            if event.client is None:  # a late update from a client that has gone: ignore
                return
            gate(session.drag_target, event.target.position)

        self.links = sc.add_line_segments(
            "/virtual_links", points=np.zeros((2, 2, 3)), colors=(0, 200, 0), thickness=0.004)
        self.compare_links = sc.add_line_segments(
            "/compare_links", points=np.zeros((2, 2, 3)), colors=(90, 140, 255),
            thickness=0.003, visible=False)
        self.urdf: Urdf | None = None
        self.head: HeadScene | None = None
        self.compare_head: HeadScene | None = None
        self.frustums: dict[str, viser.CameraFrustumHandle] = {}
        self.rebuild()

    def target_now(self) -> np.ndarray:
        """Where the scenario puts the target now [m]."""
        s = self.session
        return s.system.scenario.target(s.loop.t)[0]

    # ------------------------------------------------------------------ View

    def rebuild(self) -> None:
        """The head and the camera frustums of the (new) robot."""
        sc = self.server.scene
        self.urdf = Urdf.parse(self.session.cfg.robot.urdf)
        if self.head is not None:
            self.head.remove()
        self.head = HeadScene(self.server, self.urdf, "/head")
        for f in self.frustums.values():
            f.remove()
        self.frustums = {}
        m = self.session.system.model
        narrow = {e.narrow for e in m.eyes}
        for name, cam in m.cameras.items():
            self.frustums[name] = sc.add_camera_frustum(
                f"/cameras/{name}", fov=cam.vfov_rad, aspect=cam.width / cam.height,
                scale=0.06 if name in narrow else 0.04, thickness=0.0015,
                color=(20, 90, 230) if name in narrow else (90, 90, 90))
        self._sync_compare_head()

    def show_settings(self) -> None:
        with self.session.scene_lock:
            self._sync_compare_head()
        self.show_target(self.target_now())

    def show_target(self, p: np.ndarray) -> None:
        """Put the gizmo at ``p`` unless it is there already (a server-side assignment fires
        no gizmo callback)."""
        try:  # a refused drag may have left anything in the gizmo (NaN, 2 numbers, text)
            g = np.asarray(self.gizmo.position)
            same = g.shape == (3,) and bool(np.allclose(g.astype(float), p, atol=1e-6))
        except (TypeError, ValueError):
            same = False
        if not same:
            if g.shape != (3,) or g.dtype.kind != "f":
                # viser keeps the array a client sent (np.array(message.position)) and writes
                # into it in place: a wrong length or text would make every assignment fail
                self.gizmo._impl.position = np.full(3, np.nan)
            self.gizmo.position = p

    # ------------------------------------------------------------------ posing

    def _sync_compare_head(self) -> None:
        s = self.session
        want = s.compare is not None
        urdf = self.urdf
        assert urdf is not None
        if self.compare_head is not None and (not want or self.compare_head.urdf is not urdf):
            self.compare_head.remove()
            self.compare_head = None
        if want and self.compare_head is None:
            self.compare_head = HeadScene(self.server, urdf, "/compare_head", opacity=0.35,
                                          tint=(90, 140, 255))
        if self.compare_links.visible != want:
            self.compare_links.visible = want

    def _joint_values(self, names: list[str], q: np.ndarray) -> dict[str, float]:
        out = dict(self.session.system.model.locked)  # explicit and default locks
        out.update({n: float(v) for n, v in zip(names, q, strict=False)})
        return out

    def update(self) -> None:
        """Pose everything from the latest snapshot (the ui thread, under scene_lock)."""
        s = self.session
        snap = s.snapshot
        if snap is None or snap.gen != s.gen:
            return
        m = s.system.model
        with self.server.atomic():
            if self.head is not None:
                self.head.pose(self._joint_values(m.joint_names, snap.sim_q))
                if snap.base is not None:
                    self.head.place(*snap.base)
            for name, (R, p) in snap.poses.items():
                f = self.frustums.get(name)
                if f is not None:
                    f.wxyz = vtf.SO3.from_matrix(R).wxyz
                    f.position = p
            pts = np.array([[snap.poses[e.narrow][1], tip] for e, tip in
                            zip(m.eyes, snap.tips, strict=True)])
            errs = s.narrow_errors(snap.uv)
            cols = np.array([[error_colour(e)] * 2 for e in errs], dtype=np.uint8)
            self.links.points = pts
            self.links.colors = cols
            self.target_ball.position = snap.r
            if snap.r_est is not None:
                self.estimate_ball.position = snap.r_est
            if s.playing is not None:
                self.show_target(snap.r)
            comp = s.compare
            if comp is not None and self.compare_head is not None and snap.compare_q is not None:
                cs, _ = comp
                cm = cs.model
                self.compare_head.pose(self._joint_values(cm.joint_names,
                                                          snap.compare_q[: cm.n_joints]))
                if snap.compare_links is not None:
                    self.compare_links.points = snap.compare_links
