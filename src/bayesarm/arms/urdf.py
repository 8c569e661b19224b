"""Serial arms described by a URDF chain: revolute, continuous and prismatic joints, fixed joints
folded into their neighbours (reading the file: :mod:`bayesarm.datasets.urdf`).

Joint ``j`` moves its child frame by ``T_j = Trans(xyz_j) . R_j . Motion_j`` relative to the
previous movable joint's child frame (or the base link), where ``xyz_j`` and
``R_j`` (``RPY(rpy_j)`` in the file: ``Rz(yaw) Ry(pitch) Rx(roll)``) are the joint's origin with
every fixed joint between the two folded in, and ``Motion_j`` rotates by ``q_j + offset_j``
(rad) about the unit ``axis_j`` (revolute, continuous) or translates by ``q_j + offset_j`` (m)
along it (prismatic). The probe centre is ``T_1 ... T_n . Tip . tool``: ``Tip`` folds the
fixed joints after the last movable one (to ``tip_link``), ``tool`` is a point in the tip link.

Deviations (the URDF-native parameterisation), per movable joint: ``<joint>.x``, ``.y``, ``.z``
(m, added to the origin's translation, in the parent frame), ``.roll``, ``.pitch``, ``.yaw``
(rad: the origin's rotation becomes ``R_j . Rz(yaw) Ry(pitch) Rx(roll)``, a small rotation in
the joint's own frame, so that no nominal orientation is a gimbal lock), ``.offset`` (the zero
position: rad or m); and ``tool.x``, ``tool.y``, ``tool.z`` (m, in the tip link). Seven per
joint are redundant (a revolute joint's rotation about its own axis is its offset, for one);
:func:`bayesarm.analysis.identifiability.preferred_identifiable_set` picks a maximal identifiable
set.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np
from jax import lax

from bayesarm.arms.dh_kinematics import unrolled_loop
from bayesarm.arms.serial import JOINT_TYPES, SerialArm, check_deviation
from bayesarm.errors import DataError, as_float64, label_list, typed_fields

__all__ = ["FIELDS", "TOOL", "UrdfArm", "rpy_matrix"]

#: Deviations of one movable joint, in this order.
FIELDS = ("x", "y", "z", "roll", "pitch", "yaw", "offset")
#: The name of the tool point's deviations (``tool.x``, ...).
TOOL = "tool"
_ORIGIN = {"x": "xyz", "y": "xyz", "z": "xyz", "roll": "rpy", "pitch": "rpy", "yaw": "rpy"}


def rpy_matrix(roll, pitch, yaw):
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (URDF's convention), shape (..., 3, 3)."""
    cr, sr = jnp.cos(roll), jnp.sin(roll)
    cp, sp = jnp.cos(pitch), jnp.sin(pitch)
    cy, sy = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.stack(
        [
            jnp.stack([cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr], axis=-1),
            jnp.stack([sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr], axis=-1),
            jnp.stack([-sp, cp * sr, cp * cr], axis=-1),
        ],
        axis=-2,
    )


def _frame_along(axis: np.ndarray) -> np.ndarray:
    """A rotation whose third column is ``axis`` (the identity for +z): joint motions become
    ``A Rz(theta) A^T`` and ``A Tz(s) A^T``, the same two-coordinate updates as a DH link."""
    if np.allclose(axis, [0.0, 0.0, 1.0], rtol=0, atol=1e-15):
        return np.eye(3)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[2]) > 0.9 else np.array([0.0, 0.0, 1.0])
    first = np.cross(helper, axis)
    first /= np.linalg.norm(first)
    return np.column_stack([first, np.cross(axis, first), axis])


@dataclasses.dataclass(frozen=True, eq=False)
class UrdfArm(SerialArm):
    """A URDF chain's movable joints with their origins (fixed joints folded in).

    Parameters
    ----------
    joint_names : sequence of str
        The movable joints, base to tip (the readings' column names).
    joint_types : sequence of str
        ``"revolute"`` (URDF revolute or continuous) or ``"prismatic"`` per joint.
    origin_xyz : (n, 3) array, m
    origin_rot : (n, 3, 3) array
        Each joint's origin (translation, rotation) relative to the previous movable joint's
        child frame (the base link for the first), fixed joints between them folded in.
    axis : (n, 3) array
        Unit joint axes in the joint frames.
    free : sequence of str
        The free deviations (names as in the module docstring).
    tool : (3,) array, m
        Probe centre in the tip link.
    tip : (4, 4) array
        The last movable joint's child frame to the tip link (fixed joints folded).
    offset : (n,) array
        Zero offsets (rad or m): 0 for a URDF as written, a calibrated arm's otherwise.
    base_link, tip_link, source : str
        Where the chain came from (the URDF file), for writing a calibrated one.
    limits : (n, 2) array, optional
        The joints' lower and upper limits (rad or m; +-inf where none, e.g. continuous
        joints), for plausibility checks of readings only: not part of the kinematics.
    mass : (n,) array, kg, optional
    com : (n, 3) array, m, optional
        The mass that moves with each joint and not with the next (the URDF's ``<inertial>``
        masses of its child link and of everything rigidly below it, other branches' joints at
        zero) and its centre in the joint's child frame: what :meth:`gravity_torques` loads
        the joints with (joint compliance, :mod:`bayesarm.model.compliance`).
    """

    joint_names: tuple[str, ...]
    joint_types: tuple[str, ...]
    origin_xyz: np.ndarray
    origin_rot: np.ndarray
    axis: np.ndarray
    free: tuple[str, ...]
    tool: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    tip: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(4))
    offset: np.ndarray | None = None
    name: str = "urdf arm"
    unroll: bool | None = True
    base_link: str = ""
    tip_link: str = ""
    source: str = ""
    limits: np.ndarray | None = None
    mass: np.ndarray | None = None
    com: np.ndarray | None = None

    def __post_init__(self):
        if not isinstance(self.name, str):
            raise DataError(f"UrdfArm: name must be a string, got {self.name!r}")
        names = label_list(self.joint_names, f"{self.name}: joint_names")
        types = label_list(self.joint_types, f"{self.name}: joint_types")
        n = len(names)
        if n == 0:
            raise DataError(f"{self.name}: the chain has no movable joint")
        if len(types) != n or not set(types) <= set(JOINT_TYPES):
            raise DataError(f"{self.name}: joint types must be {', '.join(JOINT_TYPES)} per joint")
        if TOOL in names or len(set(names)) != n:
            raise DataError(
                f"{self.name}: movable joint names must be distinct and not {TOOL!r}: {names}"
            )
        arrays = {}
        offset = np.zeros(n) if self.offset is None else self.offset
        for field, value, shape in (
            ("origin_xyz", self.origin_xyz, (n, 3)),
            ("origin_rot", self.origin_rot, (n, 3, 3)),
            ("axis", self.axis, (n, 3)),
            ("tool", self.tool, (3,)),
            ("tip", self.tip, (4, 4)),
            ("offset", offset, (n,)),
        ):
            arr = np.array(as_float64(value, f"{self.name}: {field}"))
            if arr.shape != shape:
                raise DataError(f"{self.name}: {field} must have shape {shape}, got {arr.shape}")
            arr.setflags(write=False)
            arrays[field] = arr
        norms = np.linalg.norm(arrays["axis"], axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-9):
            bad = [names[i] for i in np.flatnonzero(np.abs(norms - 1.0) > 1e-9)]
            raise DataError(f"{self.name}: joint axes must be unit vectors: {', '.join(bad)}")
        rot = arrays["origin_rot"]
        orthonormal = np.abs(rot @ np.swapaxes(rot, 1, 2) - np.eye(3)).max(axis=(1, 2)) < 1e-9
        if not np.all(orthonormal & (np.linalg.det(rot) > 0)):
            bad = [names[i] for i in np.flatnonzero(~orthonormal)]
            raise DataError(f"{self.name}: origin rotations must be rotations: {', '.join(bad)}")
        for field, arr in arrays.items():
            object.__setattr__(self, field, arr)
        if self.limits is not None:
            try:
                limits = np.array(self.limits, dtype=np.float64)
            except (TypeError, ValueError):
                raise DataError(
                    f"{self.name}: limits must be numbers (lower, upper per joint)"
                ) from None
            if limits.shape != (n, 2) or np.any(np.isnan(limits)):
                raise DataError(f"{self.name}: limits must have shape ({n}, 2), no NaN")
            limits.setflags(write=False)
            object.__setattr__(self, "limits", limits)
        if (self.mass is None) != (self.com is None):
            raise DataError(f"{self.name}: mass and com go together")
        if self.mass is not None:
            mass = np.array(as_float64(self.mass, f"{self.name}: mass"))
            com = np.array(as_float64(self.com, f"{self.name}: com"))
            if mass.shape != (n,) or com.shape != (n, 3) or np.any(mass < 0):
                raise DataError(
                    f"{self.name}: mass must be ({n},) kg, not negative, and com ({n}, 3) m; got "
                    f"{mass.shape} and {com.shape}"
                )
            for field, arr in (("mass", mass), ("com", com)):
                arr.setflags(write=False)
                object.__setattr__(self, field, arr)
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "joint_types", types)
        free = self._check_free()
        known = self.parameter_names()
        unknown = [f for f in free if f not in known]
        if unknown:
            raise DataError(
                f"{self.name}: unknown parameter(s) {', '.join(unknown)}; expected "
                f"<joint>.<{'|'.join(FIELDS)}> for a movable joint ({', '.join(names)}) or "
                f"{TOOL}.<x|y|z>"
            )
        object.__setattr__(self, "free", free)
        index = np.array([known.index(f) for f in free])
        index.setflags(write=False)
        object.__setattr__(self, "_index", index)
        typed_fields(self)

    def _key(self):
        arrays = (self.origin_xyz, self.origin_rot, self.axis, self.tool, self.tip, self.offset)
        if self.mass is not None:  # compiled gravity torques hold them
            arrays = (*arrays, self.mass, self.com)
        return (
            self.joint_names,
            self.joint_types,
            self.free,
            self.loop_form,
            *(a.tobytes() for a in arrays),
        )

    # -- names ----------------------------------------------------------------------------
    def parameter_names(self) -> tuple[str, ...]:
        joints = tuple(f"{j}.{f}" for j in self.joint_names for f in FIELDS)
        return (*joints, *(f"{TOOL}.{c}" for c in "xyz"))

    def parameter_unit(self, name: str) -> str:
        joint, _, field = name.rpartition(".")
        if field == "offset":
            return self.reading_units[self.joint_names.index(joint)]
        return "rad" if _ORIGIN.get(field) == "rpy" else "m"

    def prior_group(self, name: str) -> str:
        """The ``[prior]`` setting that sets this deviation's sd (see
        :mod:`bayesarm.model.priors`)."""
        joint, _, field = name.rpartition(".")
        if joint == TOOL:
            return "tool_sd_mm"
        if field == "offset":
            return "offset_sd_mm" if self.parameter_unit(name) == "m" else "offset_sd_mrad"
        return "xyz_sd_mm" if _ORIGIN[field] == "xyz" else "rpy_sd_mrad"

    def reading_limits(self) -> np.ndarray | None:
        return self.limits

    def tool_parameters(self) -> tuple[str, ...]:
        return tuple(n for n in self.free if n.startswith(f"{TOOL}."))

    def preference(self) -> tuple[str, ...]:
        """The order in which :func:`bayesarm.analysis.identifiability.preferred_identifiable_set`
        takes
        parameters: joint offsets (the zero positions, the commonest error), origin
        translations, origin rotations, then the tool point."""
        order = [f"{j}.offset" for j in self.joint_names]
        order += [f"{j}.{c}" for j in self.joint_names for c in "xyz"]
        order += [f"{j}.{r}" for j in self.joint_names for r in ("roll", "pitch", "yaw")]
        return (*order, *(f"{TOOL}.{c}" for c in "xyz"))

    # -- kinematics -----------------------------------------------------------------------
    def table(self, deviation):
        """Deviations scattered into a (num_joints + 1, 7) table (last row: the tool's x, y, z)."""
        flat = jnp.zeros(7 * self.num_joints + 3).at[self._index].add(deviation)
        tool = jnp.concatenate([flat[7 * self.num_joints :], jnp.zeros(4)])
        return jnp.concatenate([flat[: 7 * self.num_joints].reshape(-1, 7), tool[None]], axis=0)

    def _origins(self, deviation):
        """Per joint: rotation (n, 3, 3), translation (n, 3), offset (n,); tool point (3,)."""
        dev = self.table(deviation)
        n = self.num_joints
        rot = jnp.asarray(self.origin_rot) @ rpy_matrix(dev[:n, 3], dev[:n, 4], dev[:n, 5])
        trans = jnp.asarray(self.origin_xyz) + dev[:n, :3]
        return (
            rot,
            trans,
            jnp.asarray(self.offset) + dev[:n, 6],
            jnp.asarray(self.tool) + dev[n, :3],
        )

    def probe(self, deviation, q, cos_q, sin_q, marker=None):
        rot, trans, offset, tool = self._origins(deviation)
        if marker is not None:  # one point per reading: (..., 3)
            tool = tool + marker
        frames = np.stack([_frame_along(u) for u in self.axis])
        prev = np.concatenate([np.eye(3)[None], frames[:-1]])
        # In each joint's axis-aligned frame: p <- B (Rz(theta) (p + s e_z)) + c.
        b = jnp.einsum("nji,njk,nkl->nil", prev, rot, frames)
        c = jnp.einsum("nji,nj->ni", prev, trans)
        tip = jnp.asarray(self.tip)
        start = jnp.einsum("ij,...j->...i", frames[-1].T @ tip[:3, :3], tool)
        start = start + frames[-1].T @ tip[:3, 3]
        slide = self.prismatic
        turn = jnp.where(slide, 0.0, offset)
        shift = jnp.where(slide, offset, 0.0)
        batch = cos_q.shape[:-1]
        if slide.any():
            cos_q = jnp.where(slide, 1.0, cos_q)
            sin_q = jnp.where(slide, 0.0, sin_q)
            lin = jnp.where(slide, q, 0.0)
        else:
            lin = None

        def link(point, row):
            x, y, z = point
            bm, cv, co, so, sh, ce, se, *extra = row
            z = z + sh + (extra[0] if extra else 0.0)
            ct, st = ce * co - se * so, se * co + ce * so
            x, y = ct * x - st * y, st * x + ct * y
            out = tuple(bm[i, 0] * x + bm[i, 1] * y + bm[i, 2] * z + cv[i] for i in range(3))
            return out, None

        readings = [jnp.moveaxis(v, -1, 0)[::-1] for v in (cos_q, sin_q)]
        if lin is not None:
            readings.append(jnp.moveaxis(lin, -1, 0)[::-1])
        rows = (b[::-1], c[::-1], jnp.cos(turn)[::-1], jnp.sin(turn)[::-1], shift[::-1])
        init = tuple(jnp.broadcast_to(start[..., k], batch) for k in range(3))
        unroll = unrolled_loop(self.unroll, batch)
        (x, y, z), _ = lax.scan(link, init, (*rows, *readings), unroll=unroll)
        return x, y, z

    def _poses(self, deviation, q) -> list:
        """Per movable joint, its frame before and after its motion in the base frame,
        ``(before, after)`` (..., 4, 4): a product of 4x4 transforms with Rodrigues' rotation
        about each axis, independent of :meth:`probe`'s point-wise form."""
        rot, trans, offset, _ = self._origins(deviation)
        q = jnp.asarray(q)
        batch = q.shape[:-1]
        pose = jnp.broadcast_to(jnp.eye(4), (*batch, 4, 4))
        out = []
        for j, u in enumerate(self.axis):
            origin = jnp.eye(4).at[:3, :3].set(rot[j]).at[:3, 3].set(trans[j])
            before = pose @ origin
            value = q[..., j] + offset[j]
            motion = jnp.broadcast_to(jnp.eye(4), (*batch, 4, 4))
            if self.joint_types[j] == "prismatic":
                motion = motion.at[..., :3, 3].set(value[..., None] * u)
            else:
                k = jnp.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
                c, s = jnp.cos(value)[..., None, None], jnp.sin(value)[..., None, None]
                motion = motion.at[..., :3, :3].set(jnp.eye(3) + s * k + (1.0 - c) * (k @ k))
            pose = before @ motion
            out.append((before, pose))
        return out

    def positions(self, deviation, q, marker=None):
        """Probe positions (..., 3), m, from the joints' 4x4 poses (:meth:`_poses`): an
        implementation independent of :meth:`probe` (simulations use it); ``marker`` as
        :meth:`probe`'s."""
        deviation, q, marker = self.positions_arguments(deviation, q, marker)
        tool = self._origins(deviation)[3]
        tip = self._poses(deviation, q)[-1][1] @ jnp.asarray(self.tip)
        if marker is not None:
            tool = tool + jnp.asarray(marker)
        return jnp.einsum("...ij,...j->...i", tip[..., :3, :3], tool) + tip[..., :3, 3]

    def gravity_torques(self, q, gravity, payload_kg=0.0):
        """The static load on every joint (..., n) at readings ``q`` (..., n) of the arm as
        described (its offsets; no deviation): the gravity torque about a revolute joint's axis
        (N m) or force along a prismatic one's (N) of every mass after it (:attr:`mass` at
        :attr:`com`, and ``payload_kg`` at the tool point), ``gravity`` (3,) m/s^2 in the base
        frame. JAX; the loads the joints' compliance deflects them by."""
        if self.mass is None:
            raise DataError(
                f"{self.name}: no masses: joint loads need the URDF's <inertial> elements"
            )
        g = jnp.asarray(gravity, dtype=jnp.float64)
        tip = np.asarray(self.tip)
        axes, origins, weights, centres = [], [], [], []
        for j, (before, after) in enumerate(self._poses(jnp.zeros(self.num_free), q)):
            axes.append(jnp.einsum("...ij,j->...i", before[..., :3, :3], self.axis[j]))
            origins.append(before[..., :3, 3])
            mass, centre = self.mass[j], np.asarray(self.com[j])
            if j == self.num_joints - 1 and payload_kg:  # the payload at the tool point
                at = tip[:3, :3] @ np.asarray(self.tool) + tip[:3, 3]
                centre = (mass * centre + payload_kg * at) / (mass + payload_kg)
                mass = mass + payload_kg
            weights.append(mass)
            centres.append(
                jnp.einsum("...ij,j->...i", after[..., :3, :3], centre) + after[..., :3, 3]
            )
        out = []
        for j in range(self.num_joints):
            force = sum(weights[k] for k in range(j, self.num_joints)) * g
            if self.joint_types[j] == "prismatic":
                out.append(jnp.einsum("...i,i->...", axes[j], force))
                continue
            moment = sum(
                jnp.cross(centres[k] - origins[j], weights[k] * g)
                for k in range(j, self.num_joints)
            )
            out.append(jnp.sum(axes[j] * moment, axis=-1))
        return jnp.stack(out, axis=-1)

    def calibrated(self, deviation) -> UrdfArm:
        deviation = check_deviation(self, deviation, f"{self.name}: calibrated")
        rot, trans, offset, tool = (np.asarray(v) for v in self._origins(jnp.asarray(deviation)))
        return dataclasses.replace(self, origin_xyz=trans, origin_rot=rot, offset=offset, tool=tool)
