"""URDF files: the serial chain between two links as a :class:`bayesarm.arms.urdf.UrdfArm` (parsed
by
yourdfpy; meshes are not read), and a calibrated copy of the file.

The calibrated file is the original with only the movable joints' ``<origin>`` attributes
rewritten (and a non-unit ``<axis>`` as the unit axis it means; comments, links, limits,
meshes, every other element untouched): joint ``j``'s origin
becomes ``F_j^-1 . C_j'``, where ``F_j`` is the product of the fixed joints the arm folded into
it and ``C_j'`` its calibrated origin with the calibrated zero offset folded in
(``C_j . Rot(axis, offset)``, or ``. Trans(axis * offset)`` for a prismatic joint: URDF has no
offset field), so that the file's joint values mean the same readings as the data's.
"""

from __future__ import annotations

import logging
import os
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from bayesarm.arms.urdf import UrdfArm
from bayesarm.errors import DataError, as_float64, check_size, expect

__all__ = ["calibrated_urdf", "read_urdf_arm", "urdf_rpy"]

_MOVABLE = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}


#: Attributes that hold numbers, per element: how many each must hold (None: one).
_NUMBERS = {
    "origin": {"xyz": 3, "rpy": 3},
    "axis": {"xyz": 3},
    "limit": dict.fromkeys(("lower", "upper", "effort", "velocity")),
}


def _check_numbers(path: Path, joint) -> None:
    """Every number a joint states is finite and has the count URDF gives it (``xyz="1 2 3 4"``,
    ``rpy`` with two values, ``lower="nan"`` are refused, not read in part); lower <= upper."""
    for tag, attributes in _NUMBERS.items():
        element = joint.find(tag)
        if element is None:
            continue
        where = f"{path}, line {element.sourceline}: joint {joint.get('name')!r} <{tag}>"
        for key, size in attributes.items():
            text = element.get(key)
            if text is None:
                continue
            try:
                values = [float(v) for v in text.split()]
            except ValueError:
                values = []
            if len(values) != (size or 1) or not all(np.isfinite(values)):
                what = f"{size} finite numbers" if size else "a finite number"
                raise DataError(f"{where}: {key}={text!r}, expected {what}")
        lower, upper = element.get("lower"), element.get("upper")
        if tag == "limit" and lower is not None and upper is not None:
            if float(lower) > float(upper):
                raise DataError(f"{where}: lower={lower} is above upper={upper}")


def _check_tree(path: Path, root) -> None:
    """Each link has at most one parent joint and no chain of joints loops back on itself
    (either would make the chain between two links ambiguous or endless)."""
    parent = {}
    for joint in root.findall("joint"):
        child, up = joint.find("child").get("link"), joint.find("parent").get("link")
        if child in parent:
            raise DataError(
                f"{path}, line {joint.sourceline}: link {child!r} is the child of two joints "
                f"({parent[child][0]!r} and {joint.get('name')!r}); a URDF is a tree"
            )
        parent[child] = (joint.get("name"), up)
    done: set = set()
    for start in parent:
        seen, link = [], start
        while link in parent and link not in done:
            if link in seen:
                loop = " -> ".join([*seen[seen.index(link) :], link])
                raise DataError(f"{path}: the joints form a loop through links {loop}")
            seen.append(link)
            link = parent[link][1]
        done.update(seen)


def _check_xml(path: Path) -> None:
    """What yourdfpy needs and would otherwise fail on with a bare KeyError, or hang on: well-
    formed XML, a <robot> root, named links, joints with a name, a type and parent/child links,
    finite numbers of the right count, a tree (no link with two parents, no loop)."""
    from lxml import etree

    try:
        root = etree.parse(str(path)).getroot()
    except etree.XMLSyntaxError as err:
        reason = " ".join(str(err).split())  # lxml's message can span lines
        raise DataError(f"{path}: not well-formed XML ({reason})") from None
    if root.tag != "robot":
        raise DataError(f"{path}: the root element is <{root.tag}>; a URDF's is <robot>")
    for kind in ("link", "joint"):
        seen, twice = set(), set()
        for element in root.findall(kind):
            name = element.get("name")
            if not name:
                raise DataError(f"{path}, line {element.sourceline}: a <{kind}> without a name")
            (twice if name in seen else seen).add(name)
        if twice:
            raise DataError(f"{path}: <{kind}> names used twice: {', '.join(sorted(twice))}")
    for joint in root.findall("joint"):
        where = f"{path}, line {joint.sourceline}: joint {joint.get('name')!r}"
        if not joint.get("type"):
            raise DataError(f"{where}: no type attribute")
        for end in ("parent", "child"):
            element = joint.find(end)
            if element is None or not element.get("link"):
                raise DataError(f"{where}: no <{end} link=...>")
        _check_numbers(path, joint)
    _check_tree(path, root)


def _load(path: Path):
    import yourdfpy

    if not path.is_file():
        raise DataError(f"{path}: URDF file not found")
    _check_xml(path)
    # yourdfpy logs and recovers from malformed XML; the chain checks below catch what is lost.
    logging.getLogger("yourdfpy").setLevel(logging.CRITICAL)
    try:
        return yourdfpy.URDF.load(
            str(path), build_scene_graph=False, load_meshes=False, load_collision_meshes=False
        )
    except Exception as err:  # yourdfpy raises bare exceptions (KeyError, AttributeError, ...)
        raise DataError(f"{path}: not a readable URDF ({type(err).__name__}: {err})") from None


def _chain(robot, path: Path, base_link: str, tip_link: str) -> list:
    """The joints from ``base_link`` down to ``tip_link``."""
    links = set(robot.link_map)
    for key, link in (("base_link", base_link), ("tip_link", tip_link)):
        if link not in links:
            raise DataError(
                f"{path}: [arm] {key} = {link!r} is not a link of the URDF (links: "
                f"{', '.join(sorted(links))})"
            )
    parent_joint = {j.child: j for j in robot.joint_map.values()}
    chain, link = [], tip_link
    while link != base_link:
        if link not in parent_joint:
            raise DataError(
                f"{path}: tip_link {tip_link!r} is not below base_link {base_link!r} (its chain "
                f"ends at the root {link!r})"
            )
        joint = parent_joint[link]
        chain.append(joint)
        link = joint.parent
    return chain[::-1]


def _norm(vector: np.ndarray) -> float:
    """The Euclidean norm, scaled first (that of (1e300, 0, 0) overflows unscaled); inf or NaN
    for a non-finite vector."""
    big = float(np.abs(vector).max())
    return big * float(np.linalg.norm(vector / big)) if np.isfinite(big) and big > 0 else big


def _transform(joint) -> np.ndarray:
    return np.eye(4) if joint.origin is None else np.asarray(joint.origin, dtype=np.float64)


def read_urdf_arm(
    path, base_link: str, tip_link: str, *, free, tool=(0.0, 0.0, 0.0), name: str = ""
) -> UrdfArm:
    """The chain from ``base_link`` to ``tip_link`` of the URDF at ``path``; ``free`` names the
    free deviations (:mod:`bayesarm.arms.urdf`), ``tool`` (m) is the probe centre in ``tip_link``.

    Raises
    ------
    DataError
        Missing file or links, a tip not below the base, floating/planar or mimic joints in the
        chain, zero or non-finite axes and origins, no movable joint.
    """
    expect(path, (str, os.PathLike), "read_urdf_arm: path", "a .urdf file")
    expect(base_link, str, "read_urdf_arm: base_link", "a link name")
    expect(tip_link, str, "read_urdf_arm: tip_link", "a link name")
    if isinstance(free, str) or not isinstance(free, list | tuple):
        raise DataError(f"read_urdf_arm: free must be a list of parameter names, got {free!r}")
    if as_float64(tool, "read_urdf_arm: tool").shape != (3,):
        raise DataError("read_urdf_arm: tool must be 3 numbers (x, y, z in the tip link, m)")
    expect(name, str, "read_urdf_arm: name", "a label for reports")
    path = Path(path)
    robot = _load(path)
    chain = _chain(robot, path, base_link, tip_link)
    names, types, xyz, rot, axes, limits = [], [], [], [], [], []
    folded = np.eye(4)
    for joint in chain:
        where = f"{path}: joint {joint.name!r}"
        if joint.type not in (*_MOVABLE, "fixed"):
            raise DataError(
                f"{where}: type {joint.type!r} is not supported in a serial chain (expected "
                "revolute, continuous, prismatic or fixed)"
            )
        origin = _transform(joint)
        if not np.all(np.isfinite(origin)):
            raise DataError(f"{where}: <origin> has non-finite values")
        check_size(origin[:3, 3], f"{where}: <origin> xyz")
        if joint.type == "fixed":
            folded = folded @ origin
            continue
        if joint.mimic is not None:
            raise DataError(f"{where}: mimic joints are not supported (one reading per joint)")
        axis = np.asarray(joint.axis, dtype=np.float64)
        norm = _norm(axis) if axis.shape == (3,) else 0.0
        if not np.isfinite(norm) or norm < 1e-12:
            raise DataError(f"{where}: <axis xyz> must be a non-zero 3-vector, got {axis}")
        composite = folded @ origin
        names.append(joint.name)
        types.append(_MOVABLE[joint.type])
        xyz.append(composite[:3, 3])
        rot.append(composite[:3, :3])
        axes.append(axis / norm)
        limits.append(_limits(joint))
        folded = np.eye(4)
    if not names:
        raise DataError(
            f"{path}: no revolute, continuous or prismatic joint between {base_link!r} and "
            f"{tip_link!r}"
        )
    mass, com = _inertia(robot, chain, path)
    return UrdfArm(
        mass=mass,
        com=com,
        joint_names=tuple(names),
        joint_types=tuple(types),
        origin_xyz=np.array(xyz),
        origin_rot=np.array(rot),
        axis=np.array(axes),
        free=tuple(free),
        tool=np.asarray(tool, dtype=np.float64),
        tip=folded,
        name=name or f"{path.name}: {base_link} -> {tip_link}",
        base_link=base_link,
        tip_link=tip_link,
        source=str(path),
        limits=np.array(limits),
    )


def _inertia(robot, chain: list, path: Path):
    """``(mass (n,), com (n, 3))`` of every movable joint of ``chain``: the URDF's ``<inertial>``
    masses that move with it and not with the next movable joint (its child link, the links
    fixed to it, and branches off it with their joints at zero) and their centre in its child
    frame; ``(None, None)`` where the URDF states no mass below the chain's first joint."""
    movable = [j for j in chain if j.type != "fixed"]
    group = {j.child: k for k, j in enumerate(movable)}
    parent_joint = {j.child: j for j in robot.joint_map.values()}
    mass, moment = np.zeros(len(movable)), np.zeros((len(movable), 3))
    for name, link in robot.link_map.items():
        inertial = link.inertial
        if inertial is None or inertial.mass is None or float(inertial.mass) <= 0.0:
            continue
        centre = np.eye(4) if inertial.origin is None else np.asarray(inertial.origin, float)
        pose, at = centre, name
        while at not in group and at in parent_joint:  # up to the chain, other joints at zero
            joint = parent_joint[at]
            pose = _transform(joint) @ pose
            at = joint.parent
        if at in group:
            if not np.all(np.isfinite(pose)) or not np.isfinite(float(inertial.mass)):
                raise DataError(f"{path}: link {name!r}: non-finite <inertial>")
            mass[group[at]] += float(inertial.mass)
            moment[group[at]] += float(inertial.mass) * pose[:3, 3]
    if not mass.any():
        return None, None
    com = np.divide(moment, mass[:, None], out=np.zeros_like(moment), where=mass[:, None] > 0)
    return mass, com


def _limits(joint) -> tuple[float, float]:
    lim = joint.limit
    if joint.type == "continuous" or lim is None:
        return (-np.inf, np.inf)
    lower = -np.inf if lim.lower is None else float(lim.lower)
    upper = np.inf if lim.upper is None else float(lim.upper)
    return (lower, upper) if lower <= upper else (-np.inf, np.inf)


def urdf_rpy(rot) -> np.ndarray:
    """Roll, pitch, yaw (rad) of a rotation, ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (URDF's order);
    at pitch +-pi/2 (gimbal lock, where only roll -+ yaw is defined) yaw is 0."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Gimbal lock", UserWarning)
        rpy = Rotation.from_matrix(rot).as_euler("xyz")  # extrinsic x, y, z: Rz Ry Rx
    assert np.allclose(Rotation.from_euler("xyz", rpy).as_matrix(), rot, atol=1e-12), rot
    return rpy


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def calibrated_urdf(arm: UrdfArm, source=None) -> bytes:
    """The URDF ``source`` (default: the file ``arm`` was read from) with the movable joints'
    origins replaced by ``arm``'s (a calibrated arm: :meth:`UrdfArm.calibrated`), zero offsets
    folded in (module docstring). The tool point is not part of a URDF (see the sidecar)."""
    from lxml import etree

    expect(arm, UrdfArm, "calibrated_urdf: arm", "a URDF arm, e.g. Calibration.calibrated_arm")
    path = Path(source or arm.source)
    robot = _load(path)
    chain = _chain(robot, path, arm.base_link, arm.tip_link)
    tree = etree.parse(str(path), etree.XMLParser(remove_comments=False))
    elements = {j.get("name"): j for j in tree.getroot().findall("joint")}
    folded = np.eye(4)
    movable = dict(zip(arm.joint_names, range(arm.num_joints), strict=True))
    for joint in chain:
        if joint.type == "fixed":
            folded = folded @ _transform(joint)
            continue
        j = movable[joint.name]
        composite = np.eye(4)
        rot = arm.origin_rot[j]
        if arm.joint_types[j] == "prismatic":
            composite[:3, 3] = arm.origin_xyz[j] + rot @ (arm.axis[j] * arm.offset[j])
            composite[:3, :3] = rot
        else:
            composite[:3, 3] = arm.origin_xyz[j]
            turn = Rotation.from_rotvec(arm.axis[j] * arm.offset[j]).as_matrix()
            composite[:3, :3] = rot @ turn
        own = np.linalg.solve(folded, composite)
        element = elements[joint.name]
        origin = element.find("origin")
        if origin is None:
            origin = etree.SubElement(element, "origin")
        origin.set("xyz", _fmt(own[:3, 3]))
        origin.set("rpy", _fmt(urdf_rpy(own[:3, :3])))
        axis = element.find("axis")
        if axis is not None and abs(_norm(np.asarray(joint.axis, dtype=np.float64)) - 1.0) > 1e-12:
            # URDF's axis is normalised (bayesarm reads it so); not every reader does: the
            # file states the unit axis the calibration used.
            axis.set("xyz", _fmt(arm.axis[j]))
        folded = np.eye(4)
    return etree.tostring(tree, xml_declaration=True, encoding="utf-8")
