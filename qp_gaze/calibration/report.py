"""``report.md`` and its figures for ``qp-gaze calibrate``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from qp_gaze.metrics import write_atomic
from qp_gaze.report import _save, md_table


def corners_figure(examples: dict[str, tuple[np.ndarray, Any]], path: Path) -> Path:
    """One image per camera with its detected corners (corner 0 circled: the numbering)."""
    cams = list(examples)
    cols = 2 if len(cams) > 1 else 1
    rows = (len(cams) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(6.0 * cols, 4.6 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, cam in zip(axes.ravel(), cams, strict=False):
        gray, corners = examples[cam]
        ax.imshow(gray, cmap="gray", vmin=0, vmax=255)
        uv = corners.uv - 0.5  # imshow's pixel centres are integers
        ax.plot(uv[:, 0], uv[:, 1], "-", color="tab:green", lw=0.6)
        ax.plot(uv[:, 0], uv[:, 1], "o", ms=2.0, color="tab:red")
        ax.plot(uv[0, 0], uv[0, 1], "o", ms=9, mfc="none", mec="yellow", mew=1.5)
        ax.set_title(f"{cam}: {len(uv)} corners (corner 0 circled)", fontsize=9)
    fig.suptitle("Detected chessboard corners")
    return _save(fig, path)


def residuals_figure(sol: Any, path: Path) -> Path:
    """Per camera: the kinematic fit's corner residuals, and the OpenCV intrinsics' per-view
    RMS."""
    cams = list(sol.cameras)
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 3.8))
    for c in cams:
        r = sol.fit.residuals_px.get(c, np.zeros(0))
        if r.size:
            a.hist(r, bins=50, histtype="step", label=f"{c} (RMS {np.sqrt(np.mean(r**2)):.3f})")
    a.set_xlabel("corner residual of the kinematic fit [px]")
    a.set_ylabel("corners")
    a.legend(fontsize=8)
    for i, c in enumerate(cams):
        v = sol.intrinsics[c].view_rms_px
        b.plot(np.full(len(v), i) + np.linspace(-0.3, 0.3, len(v)), v, ".", label=c)
    b.set_xticks(range(len(cams)), cams, fontsize=8)
    b.set_ylabel("view RMS, intrinsics fit [px]")
    fig.suptitle("Residuals")
    return _save(fig, path)


def mapping_figure(truth: dict[str, Any], path: Path) -> Path:
    """Wide→narrow mapping error against depth, calibrated vs nominal, per eye."""
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    for eye, d in truth["mapping"].items():
        for label, style in (("calibrated", "-o"), ("nominal", ":s")):
            depths = list(d[label])
            x = [10.0 if z == "inf" else float(z) for z in depths]
            ax.plot(x, [d[label][z]["max_px"] for z in depths], style, label=f"{eye}, {label}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks([0.3, 0.5, 1, 2, 4, 10], ["0.3", "0.5", "1", "2", "4", "∞"])
    ax.axhline(0.5, color="k", lw=0.6, ls=":")
    ax.set_xlabel("depth of the point in the wide camera [m]")
    ax.set_ylabel("max error in the narrow image [px]")
    ax.legend(fontsize=8)
    ax.set_title("Where a point the wide camera sees lands in the narrow image: model vs truth")
    return _save(fig, path)


def write_report(out: Path, summary: dict[str, Any], cap: Any, sol: Any) -> None:
    figs = out / "figures"
    corners_figure(cap.examples, figs / "corners.png")
    residuals_figure(sol, figs / "residuals.png")
    parts = ["# qp_gaze calibration\n",
             f"Task file `{summary['tasks']}`; "
             + (f"images from `{summary['images']}`." if summary["images"]
                else f"the simulated head with model errors {summary['model_errors']}."),
             f"\nBoard: {summary['board']['cols']} × {summary['board']['rows']} inner corners, "
             f"{summary['board']['square_m'] * 1000:g} mm squares; board found in "
             f"{summary['images_with_board']} of {summary['images_total']} images. Timings "
             f"[s]: " + ", ".join(f"{k} {v:.1f}" for k, v in summary["timings_s"].items())
             + ".\n", "## Cameras\n"]
    rows = []
    for c, d in summary["cameras"].items():
        k = d["intrinsics"]
        rows.append([c, f"{k['fx']:.2f}", f"{k['fy']:.2f}", f"{k['cx']:.2f}", f"{k['cy']:.2f}",
                     f"{d['reprojection_rms_px']:.4f}", d["views_used"],
                     d.get("views_aligned", ""), len(d["views_rejected"]),
                     len(d["images_without_board"])])
    parts.append(md_table(["camera", "fx", "fy", "cx", "cy", "RMS [px]", "views", "aligned",
                           "outliers", "no board"], rows))
    if summary["wide_narrow"]:
        parts.append("\n## Wide → narrow (stereo, intrinsics fixed)\n")
        rows = [[e, f"{d['wide']} → {d['narrow']}", f"{d['rms_px']:.3f}", d["views_used"],
                 ", ".join(f"{x:.2f}" for x in d["translation_mm"]),
                 ", ".join(f"{x:.3f}" for x in d["rotation_deg"])]
                for e, d in summary["wide_narrow"].items()]
        parts.append(md_table(["eye", "cameras", "RMS [px]", "views", "narrow in wide [mm]",
                               "rotation vector [deg]"], rows))
    kf = summary["kinematic_fit"]
    parts.append(f"\n## Kinematics (head moving, board standing)\n\nRMS {kf['rms_px']:.3f} px "
                 f"over {kf['views_used']} views ({len(kf['views_rejected'])} outliers). "
                 "Joint zero offsets (true angle = reading + offset), with the σ the images "
                 "leave them — σ near the prior's means the images cannot tell it (the "
                 "module docs of qp_gaze.calibration.kinematic say why):\n")
    truth = summary.get("truth")
    rows = []
    for j, v in kf["joint_zero_offsets_deg"].items():
        p = kf["parameters"][f"zero:{j}"]
        row = [j, f"{v:+.4f}", f"{np.degrees(p['sigma']):.4f}",
               f"{np.degrees(p['prior_sigma']):.1f}"]
        if truth:
            t = truth["parameters"][f"zero:{j}"]
            row += [f"{np.degrees(t['true']):+.4f}", f"{np.degrees(t['error']):+.4f}"]
        rows.append(row)
    parts.append(md_table(["joint", "offset [deg]", "σ [deg]", "prior σ [deg]"]
                          + (["true [deg]", "error [deg]"] if truth else []), rows))
    parts.append("\n![corners](figures/corners.png)\n\n![residuals](figures/residuals.png)\n")
    if truth:
        mapping_figure(truth, figs / "mapping.png")
        parts.append("\n## Against the truth (simulation)\n")
        rows = [[c, *(f"{d['calibrated'][k]:+.3f}" for k in ("fx_pct", "fy_pct", "cx_px",
                                                                 "cy_px")),
                 *(f"{d['nominal'][k]:+.2f}" for k in ("fx_pct", "cx_px", "cy_px"))]
                for c, d in truth["intrinsics"].items()]
        parts.append(md_table(["camera", "fx [%]", "fy [%]", "cx [px]", "cy [px]",
                               "uncalibrated fx [%]", "cx", "cy"], rows))
        rows = []
        for e, d in truth["wide_narrow"].items():
            m = truth["mapping"][e]
            rows.append([e, f"{d['calibrated']['rotation_deg']:.4f}",
                         f"{d['calibrated']['across_mm']:.3f}",
                         f"{d['calibrated']['along_mm']:.3f}",
                         f"{max(v['max_px'] for v in m['calibrated'].values()):.3f}",
                         f"{max(v['centre_px'] for v in m['calibrated'].values()):.3f}",
                         f"{max(v['max_px'] for v in m['nominal'].values()):.1f}"])
        parts.append("\nWide → narrow: errors of the calibrated transform, and the mapping "
                     "error from 0.3 m to infinity (max over the narrow image, and at its "
                     "centre):\n\n" + md_table(
                         ["eye", "rotation [deg]", "across [mm]", "along [mm]",
                          "mapping max [px]", "mapping centre [px]", "uncalibrated max [px]"],
                         rows))
        rows = [[pair, f"{d['calibrated']['rotation_max_deg']:.4f}",
                 f"{d['calibrated']['translation_max_mm']:.3f}",
                 f"{d['nominal']['rotation_max_deg']:.3f}",
                 f"{d['nominal']['translation_max_mm']:.2f}"]
                for pair, d in truth["relative_poses"].items()]
        parts.append("\nRelative camera poses over 50 random head postures (max error):\n\n"
                     + md_table(["cameras", "rotation [deg]", "translation [mm]",
                                 "uncalibrated [deg]", "uncalibrated [mm]"], rows))
        parts.append("\n![mapping](figures/mapping.png)\n")
    write_atomic(out / "report.md", "\n".join(parts) + "\n")
