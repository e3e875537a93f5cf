"""``map --plot``: a picture of the mapped tape and its controller-path quantities.

Left, the part near the tape (faces within 1.5 tape widths of the centre line), the
tape edges coloured by edge strain, the split points and the mount frame (where the part
sits on the F/T sensor: x red, y green, z blue); right, κg, φ, the lateral
position and the edge strains over p.  matplotlib with the Agg backend (no screen).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tapeplan.geometry.mesh import SurfaceMesh
from tapeplan.path.stage import PathRows


#: The mount frame's axes in the 3D panel: this fraction of the panel's size long.
PLOT_MOUNT_AXIS_FRACTION = 0.2


def strain_span(strain_limit: float, *strains) -> float:
    """Half range of the strain colour scale: the limit or the largest known |strain| (NaN,
    an edge off the part, is ignored; all unknown gives the limit)."""
    known = np.concatenate([np.abs(np.asarray(e, float)).ravel() for e in strains])
    known = known[np.isfinite(known)]
    return float(max(strain_limit, known.max())) if known.size else float(strain_limit)


def plot_tape(path_png: Path, mesh: SurfaceMesh, name: str, width_mm: float, rows: PathRows,
              split_mm: list[float], strain_limit: float, mount=None) -> None:
    """NAME.png of ``map --plot``: the tape's edges on the part coloured by strain, and κg, φ,
    the lateral position and the edge strains over p (mm), split points marked.

    The tape is drawn over the part (fixed draw order, not mplot3d's depth sort of whole
    collections, which puts a thin part's far side over the tape), and the panel is framed
    on the tape and 1.5 widths round it (the near faces may be a CAD part's big triangles).
    ``mount``: the ``robot.mounting.MountCheck``, whose frame is drawn when it is in the panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection

    s, x, q = rows.s, rows.points, rows.quantities
    left, right, eps_left, eps_right = (rows.edges.left, rows.edges.right, rows.edges.strain_left,
                                        rows.edges.strain_right)
    fig = plt.figure(figsize=(14, 7), dpi=110)
    ax = fig.add_subplot(1, 2, 1, projection="3d", computed_zorder=False)
    centres = mesh.vertices[mesh.faces].mean(axis=1)
    from scipy.spatial import cKDTree

    near = cKDTree(x).query(centres, distance_upper_bound=1.5 * width_mm)[0] < np.inf
    tri = mesh.vertices[mesh.faces[near]]
    # mid grey at most: the strain colours' middle (coolwarm's light grey) shows on it
    shade = 0.3 + 0.35 * np.abs(mesh.face_normals[near] @ np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8]))
    ax.add_collection3d(Poly3DCollection(tri, facecolors=np.column_stack((shade, shade, shade, np.ones_like(shade))),
                                         edgecolor="none", zorder=1))
    # An edge off the part has unknown (NaN) points and strain there: draw what is known.
    span = strain_span(strain_limit, eps_left, eps_right)
    norm = plt.Normalize(-span, span)
    for edge, eps in ((left, eps_left), (right, eps_right)):
        seg = np.stack((edge[:-1], edge[1:]), axis=1)
        lc = Line3DCollection(seg, cmap="coolwarm", norm=norm, linewidths=2.5, zorder=3)
        lc.set_array(0.5 * (eps[:-1] + eps[1:]))
        ax.add_collection3d(lc)
    ax.plot(*x.T, color="k", lw=0.8, zorder=4)
    for p in split_mm:
        k = int(np.argmin(np.abs(s - p)))
        ax.scatter(*x[k], color="k", s=40, marker="o", zorder=5)
    pts = np.vstack([a[np.all(np.isfinite(a), axis=1)] for a in (x, left, right)])
    lo, hi = pts.min(axis=0) - 1.5 * width_mm, pts.max(axis=0) + 1.5 * width_mm
    mid, half = 0.5 * (lo + hi), 0.5 * np.max(hi - lo)
    title = f"{name}: tape edges coloured by strain, split points ●"
    if mount is not None:
        if np.all(np.abs(mount.point_mm - mid) <= half):
            for k, colour in enumerate(("r", "g", "b")):
                ax.quiver(*mount.point_mm, *(PLOT_MOUNT_AXIS_FRACTION * 2 * half * mount.axes[:, k]),
                          color=colour, lw=2, zorder=6)
            title += "\nmount frame (part on the sensor): x red, y green, z blue"
        else:
            title += f"\nmount point ({', '.join(f'{a:.0f}' for a in mount.point_mm)}) mm: off this panel"
    ax.set(xlim=(mid[0] - half, mid[0] + half), ylim=(mid[1] - half, mid[1] + half),
           zlim=(mid[2] - half, mid[2] + half), xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)")
    ax.set_title(title)
    fig.colorbar(lc, ax=ax, shrink=0.6, label="edge strain (–)")
    panels = [("κg (1/mm)", [q.kappa_g]), ("φ (rad)", [q.phi]), ("lateral π_l (mm)", [q.lateral]),
              ("edge strain (%)", [100 * eps_left, 100 * eps_right])]
    for i, (label, ys) in enumerate(panels):
        a = fig.add_subplot(4, 2, 2 * i + 2)
        for y, style in zip(ys, ("-", "--")):
            a.plot(s, y, style, lw=1.2)
        for p in split_mm:
            a.axvline(p, color="k", lw=0.6, ls=":")
        if i == 3:
            a.axhline(100 * strain_limit, color="r", lw=0.6)
            a.axhline(-100 * strain_limit, color="r", lw=0.6)
            a.legend(["left (+e2)", "right (−e2)"], fontsize=7)
        if not any(np.isfinite(y).any() for y in ys):
            a.text(0.5, 0.5, "unknown (the tape edges leave the part)", transform=a.transAxes,
                   ha="center", va="center", fontsize=8)
        a.set_ylabel(label, fontsize=8)
        a.tick_params(labelsize=7)
    a.set_xlabel("p (mm)")
    fig.tight_layout()
    fig.savefig(path_png, format="png")
    plt.close(fig)


def plot_simulation(path, log, target_n: float) -> None:
    """sim.png in the layout of the paper's Fig. 9: ξ, errors, forces, torques over time, phases shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(log.t)
    ph = np.asarray(log.phase)
    xi, e, f = np.asarray(log.xi), np.asarray(log.e), np.asarray(log.force_c)
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    for a in ax:
        for p, colour in ((1, "#e8f0ff"), (2, "#eaffea"), (3, "#fff0e0")):
            m = ph == p
            if m.any():
                a.axvspan(t[m][0], t[m][-1], color=colour, zorder=0)
        a.grid(alpha=0.3)
    ax[0].plot(t, xi[:, 0] * 1000, label="ξ1")
    ax[0].plot(t, xi[:, 1] * 1000, label="ξ2")
    ax[0].plot(t, xi[:, 2] * 1000, label="ξ3")
    ax[0].set_ylabel("ξ (mm)")
    ax[1].plot(t, e[:, 0] * 1000, label="e1")
    ax[1].plot(t, e[:, 1] * 1000, label="e2")
    ax[1].set_ylabel("error (mm)")
    ax[2].plot(t, f[:, 0], label="f1")
    ax[2].plot(t, f[:, 1], label="f2")
    ax[2].plot(t, -f[:, 2], label="−f3 (normal)")
    ax[2].axhline(target_n, color="k", lw=0.6, ls="--")
    ax[2].set_ylabel("force (N)")
    for i, n in enumerate(("m1", "m2", "m3")):
        ax[3].plot(t, f[:, 3 + i] * 1000, label=n)
    ax[3].set_ylabel("torque (mN·m)")
    ax[3].set_xlabel("t (s)")
    for a in ax:
        a.legend(loc="upper right", fontsize=8)
    fig.suptitle("tapeplan simulate: phases 1 contact, 2 application, 3 release")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png", metadata={"Software": None})
    plt.close(fig)
