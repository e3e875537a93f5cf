"""Draw docs/mount.png: how a part sits on the F/T sensor (``placement.mount``), side views.

Left, the convention in the mount frame (x right, z down the page: the flange axis, from
the robot through the sensor towards the roll, as in the cell): the flange, the sensor
stack (heights from the default cell), the mount frame at the centre of the sensor's
face, the part on it with the tape on its +z side facing the roll, the mesh's frame O
and the mount pose xyz — where O's origin is in the mount frame (rpy: how O is turned).
Right, to scale, the shared counter part (tests/data/realparts, 305 mm disc 25.8 mm thick,
its mesh origin 256 mm below its underside): without ``placement.mount`` the mesh origin is
the mount point and the part floats 256 mm off the sensor (``map`` warns); with
``mount: {xyz: [-41, -158, -256], rpy: [0, 0, 0]}`` its underside sits centred on it.

Run: python scripts/draw_mount.py [OUT.png]   (default docs/mount.png; deterministic, the
output is committed).
"""

from __future__ import annotations

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from tapeplan.formats.cell_file import load_cell  # noqa: E402

OUT = Path(__file__).resolve().parent.parent / "docs" / "mount.png"
RED, GREEN, BLUE, TAPE = "tab:red", "tab:green", "tab:blue", "#ff8c00"


def axes_xz(ax, x, z, length, label, colour_x=RED, colour_z=BLUE, **text):
    """A frame's x (right) and z (down the page) axes at (x, z), mm, with a label."""
    kw = dict(head_width=0.18 * length, head_length=0.22 * length, length_includes_head=True, lw=1.8)
    ax.arrow(x, z, length, 0, color=colour_x, **kw)
    ax.arrow(x, z, 0, length, color=colour_z, **kw)
    ax.text(x + length * 1.05, z - 0.08 * length, "x", color=colour_x, fontsize=8)
    ax.text(x + 0.1 * length, z + length * 1.15, "z", color=colour_z, fontsize=8)
    ax.text(x - 0.1 * length, z - 0.18 * length, label, fontsize=8, ha="right", **text)


def sensor_stack(ax, cell, width=None):
    """The flange line and the sensor with its adapter plates above the mount frame (mm)."""
    s = cell.sensor
    d, h, a = s.diameter_m * 1000, s.height_m * 1000, s.adapter_thickness_m * 1000
    width = d if width is None else width
    ax.add_patch(Rectangle((-width / 2, -(h + a)), width, h, color="0.45"))
    ax.add_patch(Rectangle((-width / 2, -a), width, a, color="0.7"))
    ax.plot([-1.6 * width / 2, 1.6 * width / 2], [-(h + a)] * 2, color="k", lw=2.5)
    return h + a


def convention(ax, cell):
    top = sensor_stack(ax, cell)
    ax.text(34, -top - 3, "flange (robot above)", fontsize=8, va="bottom")
    ax.text(24, -top / 2, f"F/T sensor + adapter plates ({top:.2f} mm)", fontsize=8, va="center")
    # the part on the sensor's face, the tape on its +z side
    w, t = 130.0, 24.0
    ax.add_patch(Rectangle((-w / 2, 0), w, t, facecolor="0.85", edgecolor="0.3"))
    ax.text(-w / 2 + 3, t / 2, "part", fontsize=9, va="center")
    ax.plot([-35, 45], [t + 1, t + 1], color=TAPE, lw=5, solid_capstyle="butt")
    ax.annotate("", xy=(20, t + 17), xytext=(20, t + 1.5),
                arrowprops=dict(arrowstyle="-|>", color=TAPE, lw=1.5))
    ax.text(23, t + 11, "tape side: its normal along +z\n(≤ 90° from +z, else map warns)", fontsize=8)
    r = cell.roll.radius_mm
    ax.add_patch(Circle((-10, t + 2 + r), r, facecolor="#9fb4c7", edgecolor="#28487a"))
    ax.text(-10, t + 2 + r, "roll", fontsize=8, ha="center", va="center")
    axes_xz(ax, 0, 0, 16, "mount frame (mount point):\ncentre of the sensor's face", color="k")
    # the mesh's own frame O somewhere else: xyz is O's origin in the mount frame
    ox, oz = -118.0, -8.0
    axes_xz(ax, ox, oz, 16, "O (mesh origin)")
    ax.annotate("", xy=(ox, oz), xytext=(0, 0), arrowprops=dict(arrowstyle="-|>", color="purple", lw=1.2))
    ax.text(-80, -22, "placement.mount.xyz = O's origin\nin the mount frame (mm)", fontsize=8, color="purple",
            ha="center")
    ax.text(-150, 70, "The mount pose M = (xyz mm, rpy deg) places O in the mount frame;\n"
            "in O the mount point is −Rᵀ·xyz.  Without placement.mount (and the\n"
            "default cell's mount 0, 0): the mesh origin is the mount point and\n"
            "the mesh's +z the flange axis, towards the roll.", fontsize=8, va="top")
    ax.set_xlim(-155, 135)
    ax.set_ylim(100, -45)
    ax.set_aspect("equal")
    ax.set_xlabel("x of the mount frame (mm)")
    ax.set_ylabel("z of the mount frame (mm): down the page, towards the roll")
    ax.set_title("the convention (side view, mm)", fontsize=10)


def counter(ax, cell):
    # the counter's bounds in its own frame (trimesh: x −111.5 … 193.3, z 255.9 … 281.7)
    x0, x1, z0, z1 = -111.5, 193.3, 255.9, 281.7
    top = sensor_stack(ax, cell, width=60)
    for dx, label, shift in ((0.0, "without placement.mount:\nthe part 256 mm off the sensor", 0.0),
                             (-41.0, "with mount: {xyz: [-41, -158, -256]}:\nits underside on the sensor", -256.0)):
        colour = "0.88" if shift == 0 else "0.6"
        ax.add_patch(Rectangle((x0 + dx, z0 + shift), x1 - x0, z1 - z0, facecolor=colour, edgecolor="0.3",
                               ls="--" if shift == 0 else "-"))
        ax.text(x1 + dx + 8, 0.5 * (z0 + z1) + shift, label, fontsize=8, va="center")
    ax.plot([-40, 20], [z1 + 1] * 2, color=TAPE, lw=4)
    ax.plot([-81, -21], [z1 + 1 - 256] * 2, color=TAPE, lw=4)
    axes_xz(ax, 0, 0, 30, "mount point", color="k")
    ax.annotate("", xy=(0, z0), xytext=(0, 3), arrowprops=dict(arrowstyle="<->", color="purple", lw=1))
    ax.text(5, 130, "256 mm", color="purple", fontsize=8)
    ax.text(-150, -top - 35, "the shared counter part, to scale", fontsize=9)
    ax.set_xlim(-160, 420)
    ax.set_ylim(300, -70)
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_title("a CAD part whose mesh origin is elsewhere", fontsize=10)


def main(out: Path = OUT) -> None:
    cell = load_cell(None)
    fig, (a, b) = plt.subplots(1, 2, figsize=(14, 6.2), dpi=100, gridspec_kw={"width_ratios": [1, 1.1]})
    convention(a, cell)
    counter(b, cell)
    fig.suptitle("How the part sits on the F/T sensor: placement.mount", fontsize=12)
    fig.tight_layout()
    fig.savefig(out, format="png", metadata={"Software": None})
    plt.close(fig)


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else OUT)
