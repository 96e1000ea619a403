"""The desk URDF (table, drawer, sliding door, button + LED, switch + bulb) and a low-poly Panda.

`desk_urdf()` builds the desk from `constants.py`; the committed file `assets/desk.urdf` is its
output (regenerate with `python -m sim_bridge.panda.assets`; a test checks they agree).

`panda_urdf_path()` returns pybullet_data's Panda with its visual meshes swapped for the collision
meshes (≈3 k instead of ≈100 k triangles): TinyRenderer time is dominated by triangles, and this is
what makes a control step with both cameras fit the 40 ms budget. Kinematics and collision geometry
are untouched. The file is derived from the installed pybullet_data, so it is written to a cache
directory at first use rather than committed.
"""
from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

from sim_bridge.panda import constants as C

ASSET_DIR = Path(__file__).with_name("assets")
DESK_URDF = ASSET_DIR / "desk.urdf"

WOOD = (0.72, 0.56, 0.40, 1.0)
DARK_WOOD = (0.50, 0.36, 0.26, 1.0)
GREY = (0.60, 0.60, 0.62, 1.0)
HANDLE = (0.20, 0.20, 0.22, 1.0)


def _fmt(values) -> str:
    return " ".join(f"{v:.4f}" for v in values)


def _box(center, size, rgba, collide=True) -> str:
    origin = f'<origin xyz="{_fmt(center)}" rpy="0 0 0"/>'
    geom = f'<geometry><box size="{_fmt(size)}"/></geometry>'
    xml = f'<visual>{origin}{geom}<material name="c{_fmt(rgba)}"><color rgba="{_fmt(rgba)}"/></material></visual>'
    if collide:
        xml += f"<collision>{origin}{geom}</collision>"
    return xml


def _link(name, parts, mass=0.0) -> str:
    # Movable parts need a non-zero mass for pybullet to integrate them.
    inertia = '<inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>'
    inertial = f'<inertial><mass value="{mass}"/>{inertia}</inertial>'
    return f'<link name="{name}">{inertial}{"".join(parts)}</link>'


def _joint(name, kind, child, origin, axis=(1, 0, 0), limit=None) -> str:
    xml = f'<joint name="{name}" type="{kind}"><parent link="desk"/><child link="{child}"/>'
    xml += f'<origin xyz="{_fmt(origin)}" rpy="0 0 0"/><axis xyz="{_fmt(axis)}"/>'
    if limit is not None:
        xml += f'<limit lower="0" upper="{limit:.4f}" effort="100" velocity="1"/>'
    return xml + "</joint>"


def _desk_parts() -> list[str]:
    x0, x1 = C.TABLE_X
    y0, y1 = C.TABLE_Y
    parts = [_box(((x0 + x1) / 2, (y0 + y1) / 2, -C.TABLE_THICKNESS / 2), (x1 - x0, y1 - y0, C.TABLE_THICKNESS), WOOD)]
    # Drawer cabinet: top plate, two side walls, back wall.
    cx = (C.CABINET_X[0] + C.CABINET_X[1]) / 2
    cl = C.CABINET_X[1] - C.CABINET_X[0]
    cw = C.DRAWER_SIZE[1] + 0.02
    top_z0, top_z1 = C.CABINET_TOP_Z
    parts.append(_box((cx, C.DRAWER_Y, (top_z0 + top_z1) / 2), (cl, cw, top_z1 - top_z0), DARK_WOOD))
    for side in (-1, 1):
        parts.append(_box((cx, C.DRAWER_Y + side * (cw / 2 - 0.005), top_z0 / 2), (cl, 0.01, top_z0), DARK_WOOD))
    parts.append(_box((C.CABINET_X[1] - 0.005, C.DRAWER_Y, top_z0 / 2), (0.01, cw, top_z0), DARK_WOOD))
    # Shelf behind the sliding door: back wall, top plate, side walls.
    sx = (C.SHELF_X[0] + C.SHELF_X[1]) / 2
    sl = C.SHELF_X[1] - C.SHELF_X[0]
    sy = (C.SHELF_Y[0] + C.SHELF_Y[1]) / 2
    sw = C.SHELF_Y[1] - C.SHELF_Y[0]
    h = C.SHELF_HEIGHT
    parts.append(_box((C.SHELF_X[1] - 0.005, sy, h / 2), (0.01, sw, h), DARK_WOOD))
    parts.append(_box((sx, sy, h + 0.0075), (sl, sw, 0.015), DARK_WOOD))
    for y in C.SHELF_Y:
        parts.append(_box((sx, y, h / 2), (sl, 0.01, h), DARK_WOOD))
    # Button housing, switch base, bulb post.
    bx, by = C.BUTTON_XY
    parts.append(_box((bx, by, C.BUTTON_HOUSING[2] / 2), C.BUTTON_HOUSING, GREY))
    wx, wy = C.SWITCH_XY
    parts.append(_box((wx, wy, 0.005), (0.04, C.SWITCH_TRAVEL + 0.04, 0.01), GREY))
    px, py, pz = C.BULB_XYZ
    parts.append(_box((px, py, (pz - 0.03) / 2), (0.02, 0.02, pz - 0.03), GREY))
    return parts


def _drawer_parts() -> list[str]:
    lx, ly, h = C.DRAWER_SIZE
    t = C.DRAWER_WALL
    parts = [_box((0, 0, t / 2), (lx, ly, t), WOOD)]
    for sx in (-1, 1):
        parts.append(_box((sx * (lx / 2 - t / 2), 0, h / 2), (t, ly, h), WOOD))
    for sy in (-1, 1):
        parts.append(_box((0, sy * (ly / 2 - t / 2), h / 2), (lx, t, h), WOOD))
    front = -lx / 2
    bar_x = front - C.HANDLE_OFFSET
    parts.append(_box((bar_x, 0, C.HANDLE_Z), C.HANDLE_SIZE, HANDLE))
    post_len = C.HANDLE_OFFSET - C.HANDLE_SIZE[0] / 2
    for sy in (-1, 1):
        parts.append(_box((front - post_len / 2, sy * C.HANDLE_POST_Y, C.HANDLE_Z), (post_len, 0.01, 0.01), HANDLE))
    return parts


def desk_urdf() -> str:
    """The desk as URDF text (one fixed base link `desk`, four articulated parts, two lamps)."""
    links = [_link("desk", _desk_parts())]
    joints = []
    links.append(_link("drawer", _drawer_parts(), mass=0.5))
    joints.append(_joint("drawer_joint", "prismatic", "drawer", (C.DRAWER_CLOSED_X, C.DRAWER_Y, 0.002),
                         axis=(-1, 0, 0), limit=C.DRAWER_TRAVEL))
    knob_x = -0.005 - C.KNOB_SIZE[0] / 2
    door_center_z = C.SHELF_HEIGHT / 2
    door = [_box((0, 0, 0), (0.01, C.DOOR_WIDTH, C.SHELF_HEIGHT - 0.02), (0.85, 0.80, 0.70, 1.0)),
            _box((knob_x, 0, C.KNOB_Z - door_center_z), C.KNOB_SIZE, HANDLE)]
    links.append(_link("slide_door", door, mass=0.5))
    joints.append(_joint("slider_joint", "prismatic", "slide_door", (C.DOOR_X, C.DOOR_Y0, door_center_z),
                         axis=(0, 1, 0), limit=C.SLIDER_TRAVEL))
    cap = C.BUTTON_CAP
    links.append(_link("button", [_box((0, 0, cap[2] / 2), cap, (0.85, 0.1, 0.1, 1.0))], mass=0.05))
    joints.append(_joint("button_joint", "prismatic", "button", (*C.BUTTON_XY, C.BUTTON_HOUSING[2]),
                         axis=(0, 0, -1), limit=C.BUTTON_TRAVEL))
    knob = C.SWITCH_KNOB
    links.append(_link("switch", [_box((0, 0, knob[2] / 2), knob, HANDLE)], mass=0.05))
    joints.append(_joint("switch_joint", "prismatic", "switch",
                         (C.SWITCH_XY[0], C.SWITCH_XY[1] - C.SWITCH_TRAVEL / 2, 0.01),
                         axis=(0, 1, 0), limit=C.SWITCH_TRAVEL))
    links.append(_link("led", [_box((0, 0, 0.006), (0.03, 0.03, 0.012), C.LED_RGBA[False], collide=False)]))
    joints.append(_joint("led_joint", "fixed", "led", (*C.LED_XY, 0.0)))
    bulb = ('<visual><geometry><sphere radius="0.03"/></geometry>'
            f'<material name="bulb"><color rgba="{_fmt(C.BULB_RGBA[False])}"/></material></visual>')
    links.append(_link("bulb", [bulb]))
    joints.append(_joint("bulb_joint", "fixed", "bulb", C.BULB_XYZ))
    body = "\n  ".join(links + joints)
    return f'<?xml version="1.0"?>\n<!-- generated by sim_bridge/panda/assets.py -->\n<robot name="desk">\n  {body}\n</robot>\n'


def panda_urdf_path() -> str:
    """Path of the low-poly Panda URDF (written once per process into a cache directory)."""
    import pybullet_data

    src_dir = Path(pybullet_data.getDataPath()) / "franka_panda"
    cache = Path(os.environ.get("LCB_CACHE", Path(tempfile.gettempdir()) / "lcb_ros_cache")) / "panda"
    out = cache / "panda_lowpoly.urdf"
    text = (src_dir / "panda.urdf").read_text()
    swap = lambda m: m.group(0).replace("meshes/visual/", "meshes/collision/")  # noqa: E731
    text = re.sub(r"<visual>.*?</visual>", swap, text, flags=re.S)
    text = text.replace("package://meshes/", f"{src_dir}/meshes/")
    if not out.exists() or out.read_text() != text:
        cache.mkdir(parents=True, exist_ok=True)
        tmp = out.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(out)  # atomic: parallel dataset workers may race here
    return str(out)


if __name__ == "__main__":
    DESK_URDF.write_text(desk_urdf())
    print(f"wrote {DESK_URDF}")
