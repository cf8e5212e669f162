"""The GUI panel: the status and message lines, the camera views, the Control, Tuning and
Joints tabs, and the plots. Each input is wired through the :class:`~web.inputs.Gate` to one
session setter; after every change the panel shows the loop's actual settings again."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import viser

from qp_gaze.controllers import MODES
from web.inputs import Gate, choice, flag, real
from web.session import Session, View
from web.settings import (
    BASE_SCALE_MAX,
    BLOCKING_PRESETS,
    COMPARE_OFF,
    EXPERIMENTS,
    NOD_FREQ_MAX_HZ,
    NODDING_MODES,
    PERCEPTION_MODES,
    RENDER_SIZE,
    TUNABLE,
    WORKSPACE,
)

_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
            "#7f7f7f", "#bcbd22", "#17becf"]


class Panel(View):
    """The GUI of one viser server, kept in step with ``session``.

    Args:
        server: the viser server.
        session: what the controls change.
        gate: runs every GUI event through a session setter (see :class:`Gate`).
    """

    def __init__(self, server: viser.ViserServer, session: Session, gate: Gate) -> None:
        self.server = server
        self.session = session
        self.gate = gate
        s = session
        gui = server.gui
        gui.configure_theme(control_width="large", show_share_button=False)
        self.status_md = gui.add_markdown("starting …")
        self.message_md = gui.add_markdown("")
        blank = np.zeros((RENDER_SIZE[1] * 2, RENDER_SIZE[0] * 2, 3), np.uint8)
        self.camera_image = gui.add_image(blank, label="cameras: wide (top), narrow (bottom)",
                                          format="jpeg", jpeg_quality=80)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Control"):
            self.mode_dd = gui.add_dropdown("Mode", MODES, initial_value=s.mode,
                                            hint="controller of the main (MuJoCo) head")
            self.compare_dd = gui.add_dropdown(
                "Compare", (COMPARE_OFF, *MODES), initial_value=COMPARE_OFF,
                hint="a second, translucent head (kinematic) driven by this mode")
            self.file_dd = gui.add_dropdown("Task file", s.files, initial_value=s.file_label)
            self.perception_dd = gui.add_dropdown(
                "Perception", PERCEPTION_MODES, initial_value=s.perception_mode,
                hint="how the controller learns the target (restarts the loop); rendered is "
                     "not real time on 2 cores")
            with gui.add_folder("Experiments"):
                self.play_buttons = {}
                for label, file in EXPERIMENTS.items():
                    self.play_buttons[file] = gui.add_button(label)
                self.reset_button = gui.add_button("Reset", color="red")
            with gui.add_folder("Model errors and calibration"):
                self.errors_cb = gui.add_checkbox(
                    "Model errors", s.model_errors,
                    hint="the simulated head differs from the controller's model: links ±3 mm, "
                         "joint zeros ±1°, camera mounts ±1°, focal ±2 %, principal points "
                         "±5 px (restarts the loop)")
                self.calibrate_button = gui.add_button(
                    "Calibrate", hint="render chessboards in the simulated head's cameras, "
                    "detect the corners, solve (qp-gaze calibrate); applied when done")
                self.calibration_cb = gui.add_checkbox(
                    "Use calibration", s.use_calibration,
                    hint="the controller's model and the triangulation use the calibration")
                self.calibration_md = gui.add_markdown(s.calibration_status)
            with gui.add_folder("Moving base"):
                self.base_cb = gui.add_checkbox(
                    "Walking base", s.base_walking,
                    hint="the walking preset under the head: sway, bob, trunk yaw and roll "
                         "(restarts the loop)")
                self.base_scale = gui.add_slider("Amplitude (× preset)", 0.0, BASE_SCALE_MAX,
                                                 0.1, s.base_scale)
                self.vor_cb = gui.add_checkbox(
                    "VOR", s.vor_enabled,
                    hint="the IMU's base twist as the gaze task's feed-forward (off: the "
                         "visual loop alone)")
            with gui.add_folder("Target [m]"):
                r = s.system.scenario.target(s.loop.t)[0]
                self.target_in = gui.add_vector3(
                    "Target", tuple(r), min=tuple(WORKSPACE[:, 0]),
                    max=tuple(WORKSPACE[:, 1]), step=0.01,
                    hint="or drag the gizmo in the scene")
            with gui.add_folder("Nodding"):
                nod = s.system.tasks.nodding
                self.nod_dd = gui.add_dropdown("Nodding", NODDING_MODES, initial_value=nod.mode)
                self.nod_amp = gui.add_slider("Amplitude [rad]", 0.0, 0.7, 0.01,
                                              nod.amplitude_rad)
                self.nod_freq = gui.add_slider("Frequency [Hz]", 0.0, NOD_FREQ_MAX_HZ, 0.05,
                                               nod.frequency_hz)
            with gui.add_folder("Gaze"):
                self.blocking_dd = gui.add_dropdown(
                    "Blocking", tuple(BLOCKING_PRESETS), initial_value="none",
                    hint="hold the neck (eyes only) or the eyes (neck only) still")
                cams = tuple(s.system.model.cameras)
                self.pixel_cam = gui.add_dropdown("Camera", cams, initial_value=cams[-1])
                self.pixel_u = gui.add_number("u [px]", 320.0, step=1.0)
                self.pixel_v = gui.add_number("v [px]", 240.0, step=1.0)
                self.pixel_button = gui.add_button(
                    "Look at this pixel", hint="what the camera shows there, at the current "
                    "vergence; Track resumes following the target")
                self.track_button = gui.add_button("Track the target")
            self.teleop_folder = gui.add_folder("Neck teleop [rad/s]")
        with tabs.add_tab("Tuning"):
            self.param_in: dict[tuple[str, str], Any] = {}
            for (task, attr), rng in TUNABLE.items():
                label = f"{task}.{attr}"
                value = getattr(getattr(s.system.tasks, task), attr)
                if rng is None:
                    h = gui.add_checkbox(label, bool(value))
                else:
                    h = gui.add_number(label, float(value), min=rng[0], max=rng[1],
                                       step=1e-6 if attr == "weight" else 0.1)
                self.param_in[(task, attr)] = h
        with tabs.add_tab("Joints"):
            self.joints_folder = gui.add_folder("Joint angles vs limits [rad]")
        self.plot_panel = gui.add_panel()
        self.plot_tab = self.plot_panel.add_tab("Plots")
        with self.plot_tab:
            self.err_plot = gui.add_uplot(
                self._err_data(), series=(
                    {"label": "t [s]"},
                    {"label": "left px", "stroke": "#1f77b4", "width": 2},
                    {"label": "right px", "stroke": "#d62728", "width": 2},
                    {"label": "compare max px", "stroke": "#8c8cff", "width": 1,
                     "dash": [4, 4]},
                ),
                title="narrow-camera pixel error [px]", aspect=2.0,
                scales={"x": {"time": False}, "y": {"range": [0, 40]}})
        self.plot_panel.dock_left()
        self.plot_panel.set_width(460)
        self.teleop_sliders: list[viser.GuiSliderHandle] = []
        self.teleop_stop: viser.GuiButtonHandle | None = None
        self.joint_sliders: dict[str, viser.GuiSliderHandle] = {}
        self.joint_plot: viser.GuiUplotHandle | None = None
        self.rebuild()
        self._wire()

    # ------------------------------------------------------------------ the robot's parts

    def rebuild(self) -> None:
        """The parts of the GUI that depend on the robot: teleop sliders, joint displays."""
        gui = self.server.gui
        s, gate = self.session, self.gate
        m = s.system.model
        for h in self.teleop_sliders:
            h.remove()
        for h in self.joint_sliders.values():
            h.remove()
        if self.teleop_stop is not None:
            self.teleop_stop.remove()
        self.teleop_sliders = []
        tel = s.system.tasks.teleop
        with self.teleop_folder:
            for j, v in zip(tel.joints, tel.velocity_rad_s, strict=True):
                lim = s.teleop_limit(j)
                h = gui.add_slider(j, -lim, lim, 0.01, float(v),
                                   hint="null-space velocity (TeleopTask)")
                h.on_update(lambda _e: gate(
                    s.set_teleop, [sl.value for sl in self.teleop_sliders]))
                self.teleop_sliders.append(h)
            self.teleop_stop = gui.add_button("Stop teleop")
            self.teleop_stop.on_click(lambda _e: gate(
                s.set_teleop, np.zeros(len(s.system.tasks.teleop.joints))))
        self.joint_sliders = {}
        with self.joints_folder:
            for i, j in enumerate(m.joint_names):
                lo, hi = float(m.lower[i]), float(m.upper[i])
                self.joint_sliders[j] = gui.add_slider(
                    j, lo, hi, 0.001, float(np.clip(0.0, lo, hi)), disabled=True,
                    hint=f"limits [{lo:.3f}, {hi:.3f}] rad")
        if self.joint_plot is not None:
            self.joint_plot.remove()
        series = [{"label": "t [s]"},
                  {"label": "upper limit", "stroke": "#000000", "dash": [6, 4], "width": 1},
                  {"label": "lower limit", "stroke": "#000000", "dash": [6, 4], "width": 1}]
        series += [{"label": j, "stroke": _COLOURS[i % len(_COLOURS)], "width": 1.5}
                   for i, j in enumerate(m.joint_names)]
        with self.plot_tab:
            self.joint_plot = gui.add_uplot(
                self._joint_data(), series=tuple(series),  # type: ignore[arg-type]
                title="joint angles in their limits (−1 lower, +1 upper)", aspect=1.6,
                scales={"x": {"time": False}, "y": {"range": [-1.1, 1.1]}})

    def _wire(self) -> None:
        s, gate = self.session, self.gate
        self.mode_dd.on_update(lambda _e: gate(s.set_mode, self.mode_dd.value))
        self.compare_dd.on_update(lambda _e: gate(s.set_compare, self.compare_dd.value))
        self.file_dd.on_update(lambda _e: gate(s.load_file, self.file_dd.value))
        self.perception_dd.on_update(
            lambda _e: gate(s.set_perception, self.perception_dd.value))
        for file, button in self.play_buttons.items():
            button.on_click(lambda _e, f=file: gate(s.play, f))
        self.reset_button.on_click(lambda _e: gate(s.reset))
        self.errors_cb.on_update(lambda _e: gate(s.set_model_errors, self.errors_cb.value))
        # set_base_motion reads None as "leave it": a None from the GUI must not mean that
        self.base_cb.on_update(lambda _e: gate(lambda v: s.set_base_motion(
            on=flag(v, "base motion")), self.base_cb.value))
        self.base_scale.on_update(lambda _e: gate(lambda v: s.set_base_motion(
            scale=real(v, "base motion scale")), self.base_scale.value))
        self.vor_cb.on_update(lambda _e: gate(s.set_vor, self.vor_cb.value))
        self.calibrate_button.on_click(lambda _e: gate(s.calibrate))
        self.calibration_cb.on_update(
            lambda _e: gate(s.set_use_calibration, self.calibration_cb.value))
        self.target_in.on_update(lambda _e: gate(s.set_target, self.target_in.value))
        self.blocking_dd.on_update(lambda _e: gate(s.set_blocking, self.blocking_dd.value))
        self.pixel_button.on_click(lambda _e: gate(
            s.look_at_pixel, self.pixel_cam.value, (self.pixel_u.value, self.pixel_v.value)))
        self.track_button.on_click(lambda _e: gate(s.track))
        # set_nodding reads None as "leave it": a None from the GUI must not mean that
        self.nod_dd.on_update(lambda _e: gate(lambda v: s.set_nodding(
            mode=choice(v, NODDING_MODES, "nodding mode")), self.nod_dd.value))
        self.nod_amp.on_update(lambda _e: gate(lambda v: s.set_nodding(
            amplitude_rad=real(v, "nodding amplitude")), self.nod_amp.value))
        self.nod_freq.on_update(lambda _e: gate(lambda v: s.set_nodding(
            frequency_hz=real(v, "nodding frequency")), self.nod_freq.value))
        for (task, attr), h in self.param_in.items():
            h.on_update(lambda _e, t=task, a=attr, h=h: gate(s.set_param, t, a, h.value))

    # ------------------------------------------------------------------ View

    def _assign(self, handle, value) -> None:
        """Assign a GUI value from the server without re-entering the setters."""
        with self.gate.quiet():
            if type(handle.value) is not type(value):
                # not reachable from a client (viser casts what they send to the handle's
                # type), but repair it anyway: viser's setter casts to the current type
                handle._impl.value = value
            if handle.value != value:
                handle.value = value

    def show_target(self, p: np.ndarray) -> None:
        self._assign(self.target_in, tuple(round(float(x), 3) for x in p))

    def show_settings(self) -> None:
        """Show the loop's actual settings in the GUI (after a clamp, a load or a reset)."""
        s = self.session
        tasks = s.system.tasks
        self._assign(self.mode_dd, s.mode)
        self._assign(self.compare_dd, s.compare_mode)
        self._assign(self.file_dd, s.file_label)
        self._assign(self.perception_dd, s.perception_mode)
        self._assign(self.errors_cb, s.model_errors)
        self._assign(self.base_cb, s.base_walking)
        self._assign(self.base_scale, round(float(s.base_scale), 3))
        self._assign(self.vor_cb, s.vor_enabled)
        self._assign(self.calibration_cb, s.use_calibration)
        self.calibration_md.content = s.calibration_status
        nod = tasks.nodding
        self._assign(self.nod_dd, nod.mode)
        self.nod_amp.max = max(s.nod_amplitude_max, 0.01)
        self._assign(self.nod_amp, round(float(nod.amplitude_rad), 3))
        self._assign(self.nod_freq, round(float(nod.frequency_hz), 3))
        for sl, v in zip(self.teleop_sliders, tasks.teleop.velocity_rad_s, strict=False):
            self._assign(sl, round(float(v), 3))
        for (task, attr), h in self.param_in.items():
            v = getattr(getattr(tasks, task), attr)
            self._assign(h, bool(v) if isinstance(v, bool) else float(v))
        cams = tuple(s.system.model.cameras)
        if tuple(self.pixel_cam.options) != cams:  # another robot
            self.pixel_cam.options = cams
        preset = s.blocking_preset
        if preset is not None:
            self._assign(self.blocking_dd, preset)
        self.show_target(s.system.scenario.target(s.loop.t)[0])
        self.message_md.content = f"*{s.message}*" if s.message else ""

    # ------------------------------------------------------------------ periodic

    def status_text(self) -> str:
        s = self.session
        snap = s.snapshot
        st = s.stats
        tick = np.median(st.tick_wall) * 1e3 if st.tick_wall else float("nan")
        p99 = np.percentile(st.tick_wall, 99) * 1e3 if st.tick_wall else float("nan")
        fps = st.camera_fps()
        errs = s.narrow_errors(snap.uv) if snap is not None else [float("nan")]
        err = " / ".join("—" if not math.isfinite(e) else f"{e:.1f}" for e in errs)
        play = f"playing **{s.playing}**" if s.playing else "target: **drag**"
        perc = f"{s.perception_mode}" + (f" ({snap.perception})" if snap and
                                          snap.perception else "")
        text = (f"**{s.mode}** · t {snap.t if snap else 0:.1f} s · tick {tick:.2f} ms "
                f"(p99 {p99:.2f}) · solver **{snap.status if snap else '—'}** · "
                f"RTF {st.real_time_factor():.2f} · cameras {fps:.1f} fps  \n"
                f"narrow error L/R {err} px · {play} · file {s.file_label} · "
                f"perception {perc}")
        if s.compare is not None and snap is not None:
            text += (f"  \ncompare **{s.compare_mode}**: {snap.compare_status or '—'}, "
                     f"max error {snap.compare_err:.1f} px")
        if st.dropped_ticks:
            text += f"  \n{st.dropped_ticks} late ticks dropped (machine too slow)"
        if st.tick_errors:
            text += f"  \n{st.tick_errors} ticks failed, last: {st.last_tick_error}"
        return text

    def update(self, plots: bool) -> None:
        """The status line (and, with ``plots``, the plots and joint displays) from the
        latest snapshot (the ui thread, under scene_lock)."""
        s = self.session
        snap = s.snapshot
        if snap is None or snap.gen != s.gen:
            return
        if s.playing is not None:
            self.show_target(snap.r)
        self.status_md.content = self.status_text()
        if self.calibration_md.content != (c := s.calibration_status):
            self.calibration_md.content = c
        busy = s.calibrator is not None and s.calibrator.running
        if self.calibrate_button.disabled != busy:
            self.calibrate_button.disabled = busy
        if not plots:
            return
        m = s.system.model
        for j, name in enumerate(m.joint_names):
            h = self.joint_sliders.get(name)
            if h is not None:
                h.value = float(np.clip(snap.q[j], h.min, h.max))
        self.err_plot.data = self._err_data()
        if self.joint_plot is not None:
            self.joint_plot.data = self._joint_data()

    def _err_data(self) -> tuple[np.ndarray, ...]:
        P = self.session.plot
        if not P or len(P["t"]) < 2:
            return tuple(np.array([0.0, 1e-3]) for _ in range(4))
        return tuple(np.asarray(P[k], float) for k in
                     ("t", "err_left", "err_right", "err_compare"))

    def _joint_data(self) -> tuple[np.ndarray, ...]:
        P = self.session.plot
        names = self.session.system.model.joint_names
        t = np.asarray(P["t"], float) if P and len(P["t"]) >= 2 else np.array([0.0, 1e-3])
        ones = np.ones(len(t))
        out = [t, ones, -ones]
        for j in names:
            out.append(np.asarray(P[f"q:{j}"], float) if len(P["t"]) >= 2 else 0 * ones)
        return tuple(out)
