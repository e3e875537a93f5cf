"""Draw docs/cell.png: the default work cell in a side view (x–z) and a top view (x–y).

Everything is read from the package: the cell file (tapeplan/data/default_cell.yaml via
``load_cell``) and the iiwa 14 model (``load_robot``), so the picture follows the files.
Shown: the obstacle boxes (table, wall, roll stand), the roll on its axis through the
tool frame origin, the tool frame T (x red, y green, z blue; z points from the part into
the roll, i.e. down), the robot at the cell's home pose as a polyline through the link
frame origins link_0 … link_7 and the flange, the sensor stack and the part's object
frame O under the flange, the world axes and the main dimensions, all in mm.

Run: python scripts/draw_cell.py [OUT.png]   (default docs/cell.png; deterministic, the
output is committed).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pinocchio as pin  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from tapeplan.formats.cell_file import load_cell  # noqa: E402
from tapeplan.robot.model import load_robot  # noqa: E402

OUT = Path(__file__).resolve().parent.parent / "docs" / "cell.png"
LINKS = ["link_0", "link_1", "link_2", "link_3", "link_4", "link_5", "link_6", "link_7", "flange"]
AXIS_COLOURS = ("tab:red", "tab:green", "tab:blue")
BOX_COLOURS = {"table": "#d9c7a7", "wall": "#c8c8c8", "roll stand": "#9fb4c7"}
#: Size of the part drawn under the sensor (mm): only an indication, the real part is the mesh.
PART_INDICATOR_MM = (80.0, 25.0)


def finish_inset(ax, inset, xlim, ylim, title: str) -> None:
    """Limits, equal aspect, small ticks and a title on a zoomed inset, and its frame on ax."""
    inset.set_xlim(*xlim)
    inset.set_ylim(*ylim)
    inset.set_aspect("equal")
    inset.tick_params(labelsize=6)
    inset.set_title(title, fontsize=7)
    ax.indicate_inset_zoom(inset, edgecolor="0.4")

def box_corners(size_m: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """The 8 corners (mm, world) of a box of ``size_m`` centred at ``pose`` (4×4, m)."""
    half = 0.5 * np.asarray(size_m)
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    local = signs * half
    return (pose[:3, :3] @ local.T).T * 1000 + pose[:3, 3] * 1000


def outline(points2d: np.ndarray) -> np.ndarray:
    """Convex outline (counter-clockwise) of 2D points: the silhouette of a box in a view."""
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points2d)
    return points2d[hull.vertices]


def frame_origins(robot, q: np.ndarray) -> tuple[np.ndarray, dict]:
    """Origins (mm, world = base here) of LINKS and the frames' poses (4×4, m) at q."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.asarray(q, dtype=float))
    poses = {n: data.oMf[robot.model.getFrameId(n)].homogeneous for n in LINKS}
    return np.array([poses[n][:3, 3] * 1000 for n in LINKS]), poses


def arrow(ax, origin, vec, colour, label, scale=70.0, text_off=(0, 0), fontsize=8):
    o, v = np.asarray(origin, float), np.asarray(vec, float) * scale
    ax.annotate("", xy=o + v, xytext=o, arrowprops=dict(arrowstyle="-|>", color=colour, lw=1.8,
                                                        shrinkA=0, shrinkB=0), zorder=6)
    ax.text(*(o + v * 1.12 + np.asarray(text_off)), label, color=colour, fontsize=fontsize, ha="center",
            va="center", zorder=7)


def out_of_page(ax, origin, sign, colour, label, r=9.0, text_off=(14, -14), fontsize=8):
    """An axis normal to the drawing: ⊙ towards the viewer (sign > 0), ⊗ away from him."""
    ax.add_patch(Circle(origin, r, fill=False, ec=colour, lw=1.5, zorder=6))
    if sign > 0:
        ax.plot(*origin, marker="o", ms=2.5, color=colour, zorder=7)
    else:
        d = r * 0.7
        ax.plot([origin[0] - d, origin[0] + d], [origin[1] - d, origin[1] + d], color=colour, lw=1.2, zorder=7)
        ax.plot([origin[0] - d, origin[0] + d], [origin[1] + d, origin[1] - d], color=colour, lw=1.2, zorder=7)
    ax.text(origin[0] + text_off[0], origin[1] + text_off[1], label, color=colour, fontsize=fontsize, zorder=7)


def dimension(ax, a, b, text, offset, fontsize=8, text_shift=(0, 0), rotation=0):
    """A dimension line between the points a and b, moved by ``offset`` (mm), with its text."""
    a, b, off = np.asarray(a, float), np.asarray(b, float), np.asarray(offset, float)
    ax.plot([a[0], a[0] + off[0]], [a[1], a[1] + off[1]], color="0.45", lw=0.6, ls=":", zorder=3)
    ax.plot([b[0], b[0] + off[0]], [b[1], b[1] + off[1]], color="0.45", lw=0.6, ls=":", zorder=3)
    ax.annotate("", xy=b + off, xytext=a + off,
                arrowprops=dict(arrowstyle="<|-|>", color="0.25", lw=0.8, shrinkA=0, shrinkB=0), zorder=4)
    m = 0.5 * (a + b) + off + np.asarray(text_shift, float)
    ax.text(*m, text, fontsize=fontsize, ha="center", va="center", rotation=rotation, zorder=8,
            bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.9))


def sensor_and_part(flange: np.ndarray, cell, idx: tuple[int, int]):
    """Silhouettes (mm, 2D in the view's axes ``idx``) of the sensor stack and a part
    indicator along the flange z axis, and the object frame's origin."""
    stack = (cell.sensor.height_m + cell.sensor.adapter_thickness_m) * 1000
    radius = 0.5 * cell.sensor.diameter_m * 1000
    R, p = flange[:3, :3], flange[:3, 3] * 1000

    def block(half_x, half_y, z0, z1):
        pts = [p + R @ np.array([sx * half_x, sy * half_y, z]) for sx in (-1, 1) for sy in (-1, 1)
               for z in (z0, z1)]
        return outline(np.array(pts)[:, list(idx)])

    sensor = block(radius, radius, 0.0, stack)
    w, h = PART_INDICATOR_MM
    part = block(0.5 * w, 0.5 * w, stack, stack + h)
    T_wo = flange @ cell.flange_to_object
    return sensor, part, T_wo[:3, 3] * 1000


def draw_view(ax, cell, robot, origins, poses, idx, title):
    """One view: ``idx`` = (0, 2) side (x–z), (0, 1) top (x–y)."""
    i, j = idx
    side = idx == (0, 2)
    base = cell.base_pose
    # Obstacles (world frame), drawn far to near so the stand stays visible.
    for box in sorted(cell.obstacles, key=lambda b: -b.size_m.prod()):
        corners = box_corners(box.size_m, box.pose)[:, [i, j]]
        ax.add_patch(Polygon(outline(corners), closed=True, fc=BOX_COLOURS.get(box.name, "#dddddd"),
                             ec="0.35", lw=0.8, zorder=1 if box.name != "roll stand" else 2))
        c = box.pose[:3, 3] * 1000
        if box.name == "table":
            where = (c[i] + 0.42 * box.size_m[i] * 1000, c[j] - (0 if side else 0.45 * box.size_m[j] * 1000))
            ax.text(where[0], where[1] + (-55 if side else 0), f"{box.name}\n{box.size_m[i] * 1000:.0f} × "
                    f"{box.size_m[j] * 1000:.0f} mm", fontsize=7, ha="center", va="center", color="0.25")
        elif box.name == "wall":
            ax.text(c[i] + 45, c[j] - (300 if side else 0), box.name, fontsize=7, rotation=90, ha="left",
                    va="center", color="0.25")
        elif box.name == "roll stand":
            if side:
                ax.text(c[i] + 22, c[j] - 40, "roll\nstand", fontsize=7, ha="left", va="center", color="0.25")
    # The roll: a circle about its axis (T's y, along world y) in the side view, a
    # rectangle of the roll's length in the top view.
    T = cell.tool_pose
    tp = T[:3, 3] * 1000
    r, L = cell.roll.radius_mm, cell.roll.length_mm
    axis = T[:3, 1]
    if side:
        ax.add_patch(Circle((tp[i], tp[j]), r, fc="#444444", ec="black", lw=0.8, zorder=4))
    else:
        a, b = tp - 0.5 * L * axis, tp + 0.5 * L * axis
        ax.add_patch(Rectangle((tp[i] - r, min(a[j], b[j])), 2 * r, L, fc="#444444", ec="black", lw=0.8, zorder=4))
    # The robot at home: base frame B, then the link frame origins.
    pts = (base[:3, :3] @ (origins.T / 1000)).T * 1000 + base[:3, 3] * 1000
    ax.plot(pts[:, i], pts[:, j], "-", color="tab:orange", lw=3.0, solid_capstyle="round", zorder=5)
    ax.plot(pts[:, i], pts[:, j], "o", color="black", ms=3.5, zorder=6)
    labelled = {"link_2": (-30, 10), "link_4": (0, 14), "link_6": (0, 14), "flange": (0, -14)} if side else \
        {"link_4": (0, 14), "flange": (0, -16)}
    for name, pt in zip(LINKS, pts):
        if name in labelled:
            dx, dy = labelled[name]
            ax.annotate(name, (pt[i], pt[j]), xytext=(dx, dy), textcoords="offset points", fontsize=7,
                        ha="center", va="center", zorder=8)
    # Sensor stack and part indicator under the flange, and the object frame O.
    flange = base @ poses["flange"]
    sensor, part, o = sensor_and_part(flange, cell, idx)
    # Seen from above the part (under the sensor) is the farther one: drawn first.
    ax.add_patch(Polygon(part, closed=True, fc="#e9a3a3", ec="black", lw=0.6, zorder=6))
    ax.add_patch(Polygon(sensor, closed=True, fc="#6b8e23", ec="black", lw=0.6, zorder=6.5 if side else 6.2))
    ax.plot(o[i], o[j], "k+", ms=6, zorder=7)
    ax.annotate("sensor + adapters (green),\npart indicated (pink), O (+)", (o[i], o[j]),
                xytext=(70, -55) if side else (40, -60), textcoords="offset points", fontsize=7, ha="center",
                arrowprops=dict(arrowstyle="-", color="0.3", lw=0.6), zorder=8)
    # World axes W at the base (= W here) and the tool frame T.
    w0 = (base[:3, 3] * 1000)[[i, j]]
    arrow(ax, w0 + (0 if side else 0), (1, 0), "black", "x_W", scale=160, text_off=(0, -18))
    arrow(ax, w0, (0, 1), "black", "z_W" if side else "y_W", scale=160, text_off=(-25, 0))
    if side:
        out_of_page(ax, w0 + np.array([-40, -40]), -1, "black", "y_W (into the page)", r=10, text_off=(-60, -35))
    else:
        out_of_page(ax, w0 + np.array([-40, -40]), +1, "black", "z_W (out of the page)", r=10, text_off=(-150, -55))
    # T's axes: project each onto the view; a normal one gets a ⊙/⊗.
    normal = np.cross(np.eye(3)[i], np.eye(3)[j])  # the viewer looks along -normal
    for k, (colour, name) in enumerate(zip(AXIS_COLOURS, ("x_T", "y_T", "z_T"))):
        v = T[:3, k]
        if abs(v @ normal) > 0.9:
            out_of_page(ax, (tp[i] + 0, tp[j] + 0), np.sign(v @ normal), colour, "" if side else name, r=7,
                        text_off=(-62, 22))
        else:
            arrow(ax, (tp[i], tp[j]), (v[i], v[j]), colour, name, scale=95,
                  text_off=(8, 0) if abs(v[j]) > 0.5 else (0, 10))
    ax.set_title(title, fontsize=10)
    ax.set_aspect("equal")
    ax.grid(True, color="0.9", lw=0.5, zorder=0)
    ax.set_axisbelow(True)
    ax.set_xlabel("x_W (mm)")
    ax.set_ylabel("z_W (mm)" if side else "y_W (mm)")
    ax.tick_params(labelsize=8)


def main(out: Path = OUT) -> None:
    cell = load_cell()
    robot = load_robot()
    origins, poses = frame_origins(robot, cell.home_q)
    tp = cell.tool_pose[:3, 3] * 1000
    r = cell.roll.radius_mm

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(16, 8.2), dpi=110, gridspec_kw=dict(width_ratios=[1.22, 1]))
    draw_view(ax1, cell, robot, origins, poses, (0, 2), "Side view (x–z plane of the world W)")
    draw_view(ax2, cell, robot, origins, poses, (0, 1), "Top view (x–y plane of W)")
    ax1.set_xlim(-720, 1160)
    ax1.set_ylim(-160, 1450)
    ax2.set_xlim(-720, 1160)
    ax2.set_ylim(-660, 660)
    # Dimensions: where the roll axis is, seen from the base.
    dimension(ax1, (0, 0), (tp[0], 0), f"{tp[0]:.0f} mm", (0, -95))
    dimension(ax1, (tp[0], 0), (tp[0], tp[2]), f"{tp[2]:.0f} mm", (-95, 0), rotation=90)
    ax1.plot([tp[0] - 95, tp[0]], [tp[2], tp[2]], color="0.45", lw=0.6, ls=":")
    dimension(ax2, (0, 0), (tp[0], 0), f"{tp[0]:.0f} mm", (0, -230))
    home = ", ".join(f"{v:.0f}" for v in np.degrees(cell.home_q))
    ax1.text(-700, 1400, f"robot at home q = ({home})°\nbase B = W; polyline: link_0 … link_7, flange",
             fontsize=8, va="top", color="tab:orange")

    # Insets: the roll close up.  Side: the tool frame and the process distances along
    # e3 = z_T (ξ3 is measured from the path point to T's origin along e3, so the part's
    # surface lies ξ3 above the roll axis, against z_T).  Top: the roll's length.
    p = cell.process
    layer = cell.roll.layer_thickness_mm
    ins = ax1.inset_axes([0.40, 0.50, 0.59, 0.47])
    ins.add_patch(Circle((tp[0], tp[2]), r, fc="#8a8a8a", ec="black", lw=0.8, zorder=2))
    ins.add_patch(Circle((tp[0], tp[2]), r - layer, fc="#3a3a3a", ec="black", lw=0.6, zorder=3))
    stand = next(b for b in cell.obstacles if b.name == "roll stand")
    sc = box_corners(stand.size_m, stand.pose)[:, [0, 2]]
    ins.add_patch(Polygon(outline(sc), closed=True, fc=BOX_COLOURS["roll stand"], ec="0.35", lw=0.8, zorder=1))
    arrow(ins, (tp[0], tp[2]), (1, 0), AXIS_COLOURS[0], "x_T", scale=26, text_off=(2, 2.5), fontsize=8)
    arrow(ins, (tp[0], tp[2]), (0, -1), AXIS_COLOURS[2], "z_T = e3", scale=26, text_off=(-11, 3), fontsize=8)
    out_of_page(ins, (tp[0], tp[2]), +1, AXIS_COLOURS[1], "y_T = roll axis\n(out of the page)", r=1.6,
                text_off=(-60, -14), fontsize=7)
    end = (tp[0] + r * np.cos(np.radians(40)), tp[2] - r * np.sin(np.radians(40)))
    dimension(ins, (tp[0], tp[2]), end, "", (0, 0))
    ins.text(tp[0] + 24, tp[2] - 14, f"R {r:.0f} mm, {layer:.0f} mm compliant layer",
             fontsize=7, va="center")
    for xi3, label, colour in (
            (p.approach_distance_mm, f"approach ξ3 = {p.approach_distance_mm:.0f} mm: "
             f"gap {p.approach_distance_mm - r:.0f} mm", "tab:purple"),
            (p.contact_distance_mm, f"contact ξ3 = {p.contact_distance_mm:.0f} mm: "
             f"{r - p.contact_distance_mm:.0f} mm pressed in", "tab:brown")):
        z = tp[2] + xi3
        ins.plot([tp[0] - 22, tp[0] + 22], [z, z], color=colour, lw=1.2, ls="--", zorder=4)
        ins.text(tp[0] + 24, z + (1.5 if xi3 > r else -1.5), label, color=colour, fontsize=7, va="center")
    x_dim = tp[0] - 26
    dimension(ins, (x_dim, tp[2]), (x_dim, tp[2] + p.approach_distance_mm), "", (0, 0))
    ins.text(x_dim - 2, tp[2] + 0.62 * p.approach_distance_mm, "ξ3", fontsize=9, ha="right", va="center")
    ins.text(tp[0] + 24, tp[2] - 5, f"T: roll axis at ({tp[0]:.0f}, {tp[1]:.0f}, {tp[2]:.0f}) mm", fontsize=7,
             va="center")
    finish_inset(ax1, ins, (tp[0] - 62, tp[0] + 122), (tp[2] - 30, tp[2] + 40),
                 "the roll, side view (mm); dashed: the part's surface at the path point")

    top = ax2.inset_axes([0.60, 0.60, 0.38, 0.37])
    axis = cell.tool_pose[:3, 1]
    half = 0.5 * cell.roll.length_mm
    top.add_patch(Rectangle((tp[0] - r, tp[1] - half), 2 * r, 2 * half, fc="#8a8a8a", ec="black", lw=0.8,
                            zorder=2))
    arrow(top, (tp[0], tp[1]), (1, 0), AXIS_COLOURS[0], "x_T", scale=22, text_off=(3, 3), fontsize=8)
    arrow(top, (tp[0], tp[1]), (axis[0], axis[1]), AXIS_COLOURS[1], "y_T", scale=22, text_off=(6, 0), fontsize=8)
    out_of_page(top, (tp[0], tp[1]), -1, AXIS_COLOURS[2], "z_T\n(into the\npage)", r=2.2, text_off=(-40, 4),
                fontsize=7)
    dimension(top, (tp[0] + r, tp[1] - half), (tp[0] + r, tp[1] + half), f"{cell.roll.length_mm:.0f} mm",
              (28, 0), fontsize=7, rotation=90)
    dimension(top, (tp[0] - r, tp[1] + half), (tp[0] + r, tp[1] + half), f"{2 * r:.0f} mm", (0, 7), fontsize=7)
    finish_inset(ax2, top, (tp[0] - 45, tp[0] + 60), (tp[1] - 42, tp[1] + 48), "the roll from above (mm)")
    ax2.text(-700, 630, "the roll axis y_T runs along −y_W", fontsize=8, va="top")

    fig.suptitle("tapeplan default work cell (tapeplan/data/default_cell.yaml), all lengths in mm", fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, metadata={"Software": None})
    plt.close(fig)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT)
