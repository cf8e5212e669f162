"""The head from its URDF, drawn with viser primitives and posed by joint angles.

The robots of this project are written by ``robots/generate.py`` with primitive visuals only
(box, cylinder, sphere), so no mesh loader is needed: every URDF joint becomes a scene node at
its origin in the parent link, with a child node rotated (or shifted) by the joint value, and
the link's visuals hang under that child. Posing the head is then one ``wxyz``/``position``
update per movable joint.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import viser
import viser.transforms as vtf


def _floats(text: str | None, n: int, default: float = 0.0) -> np.ndarray:
    if not text:
        return np.full(n, default)
    vals = [float(v) for v in text.split()]
    if len(vals) != n:
        raise ValueError(f"expected {n} numbers, got {text!r}")
    return np.array(vals)


def _origin(el: ET.Element | None) -> tuple[np.ndarray, np.ndarray]:
    """(wxyz, xyz) of a URDF <origin> (rpy: fixed-axis roll, pitch, yaw)."""
    if el is None:
        return np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3)
    rpy = _floats(el.get("rpy"), 3)
    xyz = _floats(el.get("xyz"), 3)
    return vtf.SO3.from_rpy_radians(*rpy).wxyz, xyz


@dataclass
class Visual:
    kind: str  # box | cylinder | sphere
    size: tuple[float, ...]
    rgb: tuple[int, int, int]
    wxyz: np.ndarray
    xyz: np.ndarray


@dataclass
class Joint:
    name: str
    kind: str  # revolute | continuous | prismatic | fixed
    parent: str
    child: str
    wxyz: np.ndarray
    xyz: np.ndarray
    axis: np.ndarray


@dataclass
class Urdf:
    root: str
    links: dict[str, list[Visual]]
    joints: list[Joint]  # parents before children
    children: dict[str, list[Joint]] = field(default_factory=dict)

    @classmethod
    def parse(cls, path: str | Path) -> Urdf:
        tree = ET.parse(str(path)).getroot()
        materials = {}
        for m in tree.findall("material"):
            c = m.find("color")
            if c is not None:
                materials[m.get("name")] = _rgb(c.get("rgba"))
        links: dict[str, list[Visual]] = {}
        for link in tree.findall("link"):
            vis = []
            for v in link.findall("visual"):
                geo = v.find("geometry")
                if geo is None or len(geo) == 0:
                    continue
                g = geo[0]
                mat = v.find("material")
                rgb = (180, 180, 180)
                if mat is not None:
                    col = mat.find("color")
                    rgb = _rgb(col.get("rgba")) if col is not None else materials.get(
                        mat.get("name"), rgb)
                wxyz, xyz = _origin(v.find("origin"))
                if g.tag == "box":
                    size = tuple(_floats(g.get("size"), 3))
                elif g.tag == "cylinder":
                    size = (float(g.get("radius")), float(g.get("length")))
                elif g.tag == "sphere":
                    size = (float(g.get("radius")),)
                else:  # meshes are not used by the generated robots; skip them
                    continue
                vis.append(Visual(g.tag, size, rgb, wxyz, xyz))
            links[link.get("name")] = vis
        joints = []
        for j in tree.findall("joint"):
            wxyz, xyz = _origin(j.find("origin"))
            axis = _floats(j.find("axis").get("xyz") if j.find("axis") is not None else None,
                           3)
            if not np.any(axis):
                axis = np.array([1.0, 0.0, 0.0])
            joints.append(Joint(j.get("name"), j.get("type"), j.find("parent").get("link"),
                                j.find("child").get("link"), wxyz, xyz,
                                axis / np.linalg.norm(axis)))
        child_links = {j.child for j in joints}
        roots = [name for name in links if name not in child_links]
        if len(roots) != 1:
            raise ValueError(f"{path}: expected one root link, got {roots}")
        children: dict[str, list[Joint]] = {}
        for j in joints:
            children.setdefault(j.parent, []).append(j)
        ordered: list[Joint] = []
        stack = [roots[0]]
        while stack:
            link = stack.pop()
            for j in children.get(link, []):
                ordered.append(j)
                stack.append(j.child)
        return cls(roots[0], links, ordered, children)


def _rgb(rgba: str | None) -> tuple[int, int, int]:
    v = _floats(rgba, 4, 1.0)
    return tuple(int(255 * min(max(float(c), 0.0), 1.0) + 0.5) for c in v[:3])  # type: ignore


class HeadScene:
    """A posable copy of the URDF under ``prefix`` in the viser scene.

    Args:
        server: the viser server (or a client's scene).
        urdf: the parsed robot.
        prefix: scene-tree root of this copy, e.g. ``/head``.
        opacity: None for opaque, < 1 for a translucent (compare) head.
        tint: optional colour that replaces every material (for the compare head).
    """

    def __init__(self, server: viser.ViserServer, urdf: Urdf, prefix: str,
                 opacity: float | None = None, tint: tuple[int, int, int] | None = None) -> None:
        self.urdf = urdf
        self.prefix = prefix.rstrip("/")
        self._handles: list[viser.SceneNodeHandle] = []
        self._motion: dict[str, tuple[Joint, viser.FrameHandle]] = {}
        scene = server.scene
        root = scene.add_frame(self.prefix, show_axes=False)
        self._handles.append(root)
        path = {urdf.root: self.prefix}
        self._add_visuals(scene, path[urdf.root], urdf.root, opacity, tint)
        for j in urdf.joints:
            base = f"{path[j.parent]}/{j.name}"
            self._handles.append(scene.add_frame(base, show_axes=False, wxyz=j.wxyz,
                                                 position=j.xyz))
            moving = scene.add_frame(f"{base}/q", show_axes=False)
            self._handles.append(moving)
            if j.kind != "fixed":
                self._motion[j.name] = (j, moving)
            path[j.child] = f"{base}/q"
            self._add_visuals(scene, path[j.child], j.child, opacity, tint)

    def _add_visuals(self, scene, parent: str, link: str, opacity, tint) -> None:
        for i, v in enumerate(self.urdf.links.get(link, [])):
            name = f"{parent}/{link}_v{i}"
            rgb = tint or v.rgb
            kw = dict(color=rgb, wxyz=v.wxyz, position=v.xyz, opacity=opacity,
                      cast_shadow=False, receive_shadow=False)
            if v.kind == "box":
                h = scene.add_box(name, dimensions=v.size, **kw)
            elif v.kind == "cylinder":
                h = scene.add_cylinder(name, radius=v.size[0], height=v.size[1],
                                       radial_segments=24, **kw)
            else:
                h = scene.add_icosphere(name, radius=v.size[0], subdivisions=2, **kw)
            self._handles.append(h)

    @property
    def movable(self) -> list[str]:
        return list(self._motion)

    def pose(self, q: dict[str, float]) -> None:
        """Set each movable joint named in ``q`` [rad or m]; others keep their value."""
        for name, value in q.items():
            entry = self._motion.get(name)
            if entry is None:
                continue
            joint, node = entry
            if joint.kind == "prismatic":
                node.position = joint.axis * value
            else:
                half = 0.5 * value
                node.wxyz = np.array([math.cos(half), *(joint.axis * math.sin(half))])

    def place(self, R: np.ndarray, p: np.ndarray) -> None:
        """Put the root link at (R, p) in the world (a moving base)."""
        root = self._handles[0]
        root.wxyz = vtf.SO3.from_matrix(np.asarray(R, float)).wxyz
        root.position = np.asarray(p, float)

    def set_visible(self, visible: bool) -> None:
        self._handles[0].visible = visible

    def remove(self) -> None:
        self._handles[0].remove()  # removes the whole subtree
        self._handles.clear()
        self._motion.clear()
