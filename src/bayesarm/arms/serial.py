"""What every engine asks of an arm, whatever describes it (a DH table, :mod:`bayesarm.arms.dh`;
a URDF chain, :mod:`bayesarm.arms.urdf`).

An arm maps its free deviations and one joint reading per movable joint to the probe centre.
Readings of revolute joints are angles (rad), of prismatic joints displacements (m); the data
carry every reading with its cosine and sine (computed once, :mod:`bayesarm.measurements.data`),
and the arm
uses the ones its joints need. Parameter names are the arm's own (``"a2"``, ``"gamma3"`` for a
DH table, ``"elbow_joint.offset"`` for a URDF); each is a length (m) or an angle (rad).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from bayesarm.errors import DataError, as_float64, expect, label_list, refuse_interface

__all__ = ["JOINT_TYPES", "SerialArm", "check_deviation", "joints_setting", "turned_readings"]

#: Movable joint types (a URDF's continuous joint is revolute without limits).
JOINT_TYPES = ("revolute", "prismatic")


class SerialArm:
    """Behaviour shared by the arm classes (frozen dataclasses with fields ``free``, ``tool``,
    ``name``, ``unroll``); subclasses define :meth:`parameter_names`, :meth:`parameter_unit`,
    :meth:`probe`, :meth:`calibrated`, :attr:`joint_types`, :attr:`joint_names` and
    :meth:`_key` (everything that defines the kinematics, for equality)."""

    def __new__(cls, *args, **kwargs):
        refuse_interface(
            cls, SerialArm, "use Arm (a DH table) or read_urdf_arm(...), or subclass it"
        )
        return super().__new__(cls)

    free: tuple[str, ...]
    tool: np.ndarray
    name: str
    unroll: bool | None

    # -- to define -------------------------------------------------------------------------
    joint_types: tuple[str, ...]
    joint_names: tuple[str, ...]

    def parameter_names(self) -> tuple[str, ...]:
        """Every deviation the arm's description has, in a fixed order."""
        raise NotImplementedError

    def parameter_unit(self, name: str) -> str:
        """``"m"`` or ``"rad"``."""
        raise NotImplementedError

    def probe(self, deviation, q, cos_q, sin_q, marker=None):
        """x, y, z of the probe centre (m) with the free ``deviation`` applied, for readings
        ``q`` (..., num_joints) given with their cosines and sines: the kinematics every
        measurement uses. ``marker`` (..., 3), m: a point per reading added to the tool point in
        the tip frame (a marker of a rigid body, :mod:`bayesarm.model.markers`); the probe is
        affine in it."""
        raise NotImplementedError

    def calibrated(self, deviation) -> SerialArm:
        """The arm with ``deviation`` (over :attr:`free`) folded into its nominal description."""
        raise NotImplementedError

    def _key(self) -> tuple:
        raise NotImplementedError

    def preference(self) -> tuple[str, ...]:
        """Every parameter, in the order ``free = "auto"`` takes them while they add to what the
        data identify (:func:`bayesarm.analysis.identifiability.preferred_identifiable_set`)."""
        raise NotImplementedError

    def tool_parameters(self) -> tuple[str, ...]:
        """The free deviations that move the tool point in the tip frame (the probe enters the
        kinematics affinely in them: a registration solves for them linearly), in ``free``'s
        order; none where the description has no free tool point (DH tables)."""
        return ()

    def reading_limits(self) -> np.ndarray | None:
        """(num_joints, 2) lower and upper limits of the readings (rad or m, +-inf where none)
        where the description gives them (a URDF), else None: for plausibility warnings."""
        return None

    def description_notes(self) -> list[str]:
        """Sentences about legal but implausible values of the description (for warnings)."""
        return []

    def prior_group(self, name: str) -> str | None:
        """The ``[prior]`` setting (a key of :data:`bayesarm.model.priors.GROUP_SDS`) that sets this
        deviation's sd, or None for the generic ``length_sd_mm`` / ``angle_sd_rad``."""
        return None

    # -- shared ----------------------------------------------------------------------------
    def _check_free(self) -> tuple[str, ...]:
        """Validate ``free`` against :meth:`parameter_names`; returns it as a tuple."""
        if (
            isinstance(self.free, str)
            or not isinstance(self.free, Sequence | np.ndarray)
            or not all(isinstance(n, str) for n in self.free)
        ):
            raise DataError(
                f"{self.name or 'arm'}: free must be a list of parameter names, got {self.free!r}"
            )
        free = tuple(self.free)
        if len(set(free)) != len(free):
            dup = sorted({n for n in free if free.count(n) > 1})
            raise DataError(f"{self.name}: free parameters listed twice: {', '.join(dup)}")
        if not free:
            raise DataError(f"{self.name}: no free parameters to calibrate")
        return free

    def positions_arguments(self, deviation, q, marker):
        """:meth:`positions`' arguments, checked where concrete (traced values pass): a
        deviation (num_free,), readings (..., num_joints) and a marker None or (..., 3)."""
        what = f"{self.name}: positions"
        if not isinstance(deviation, jax.core.Tracer):
            deviation = check_deviation(self, deviation, what)
        if not isinstance(q, jax.core.Tracer):
            q = as_float64(q, f"{what}: readings")
            if q.shape[-1:] != (self.num_joints,):
                raise DataError(
                    f"{what}: readings must be (..., {self.num_joints}), one per joint "
                    f"({', '.join(self.joint_names)}); got {q.shape}"
                )
        if marker is not None and not isinstance(marker, jax.core.Tracer):
            marker = as_float64(marker, f"{what}: marker")
            if marker.shape[-1:] != (3,):
                raise DataError(
                    f"{what}: marker must be 3 numbers (x, y, z, m), got {marker.shape}"
                )
        return deviation, q, marker

    def joint_indices(self, names: Sequence[str], what: str) -> tuple[int, ...]:
        """Positions of the movable joints ``names`` among :attr:`joint_names`; DataError naming
        ``what`` (the setting that lists them) for a name that is not one."""
        unknown = [j for j in names if j not in self.joint_names]
        if unknown:
            raise DataError(
                f"{what}: {', '.join(unknown)} are not movable joints of {self.name} "
                f"({', '.join(self.joint_names)})"
            )
        return tuple(self.joint_names.index(j) for j in names)

    # Equal by value (the name aside), so that compiled functions cached per arm are reused by
    # every equal arm: a dataset loaded twice, or the same arm built in two places.
    def __eq__(self, other):
        return type(other) is type(self) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())

    @property
    def num_joints(self) -> int:
        """Movable joints: one reading each."""
        return len(self.joint_types)

    @property
    def num_free(self) -> int:
        return len(self.free)

    @property
    def prismatic(self) -> np.ndarray:
        """Boolean mask over the joints: True where the joint is prismatic."""
        return np.array([t == "prismatic" for t in self.joint_types])

    @property
    def reading_units(self) -> tuple[str, ...]:
        """Unit of each joint's reading: ``"rad"`` (revolute) or ``"m"`` (prismatic)."""
        return tuple("m" if t == "prismatic" else "rad" for t in self.joint_types)

    def is_length(self) -> np.ndarray:
        """Boolean mask over ``free``: True for lengths (m), False for angles (rad)."""
        return np.array([self.parameter_unit(n) == "m" for n in self.free])

    @property
    def units(self) -> tuple[str, ...]:
        """Unit of each free deviation: ``"m"`` or ``"rad"``."""
        return tuple(self.parameter_unit(n) for n in self.free)

    @property
    def loop_form(self) -> bool | None:
        """How the joint loop compiles, for equality: True unrolled, False rolled, None rolled
        at every size (:meth:`rolled`)."""
        return None if self.unroll is None else bool(self.unroll)

    def unrolled(self):
        """The same arm, its joint loop compiled unrolled (for many gradient evaluations: NUTS)."""
        return dataclasses.replace(self, unroll=True)

    def rolled(self, every_size: bool = False):
        """The same arm, its joint loop a ``lax.scan`` compiled as one link (faster to compile:
        :mod:`bayesarm.compilation` decides where), up to ``UNROLL_FROM`` probe positions or,
        with ``every_size``, at any number (for reverse-mode derivatives:
        :func:`~bayesarm.arms.dh_kinematics.unrolled_loop`)."""
        return dataclasses.replace(self, unroll=None if every_size else False)

    def with_free(self, free: Sequence[str]):
        """The same arm with another set of free deviations."""
        return dataclasses.replace(self, free=label_list(free, f"{self.name}: free"))


def check_deviation(arm, deviation, what: str) -> np.ndarray:
    """``deviation`` as float64 of shape (arm.num_free,), ``arm`` a SerialArm; else DataError."""
    expect(arm, SerialArm, f"{what}: arm", "an Arm, a UrdfArm, or dataset.arm")
    values = as_float64(deviation, f"{what}: deviation")
    if values.shape != (arm.num_free,):
        raise DataError(
            f"{what}: deviation must have shape ({arm.num_free},) (the arm's free parameters "
            f"{', '.join(arm.free)}), got {values.shape}"
        )
    return values


def turned_readings(q, cos_q, sin_q, e):
    """``(q + e, cos(q + e), sin(q + e))`` from the readings with their cosines and sines and a
    shift ``e`` of the same shape (rad or m; JAX): the joints moved by an error model (session
    offsets, compliance, encoder harmonics). The cosines and sines of prismatic joints turn too;
    the arms do not read them."""
    ce, se = jnp.cos(e), jnp.sin(e)
    return q + e, cos_q * ce - sin_q * se, sin_q * ce + cos_q * se


def joints_setting(setting, candidates, still, table: str, where: str) -> tuple[list, list]:
    """``(chosen, still)`` of a ``[table] joints`` setting of a joint model (compliance, encoder
    harmonics): ``"auto"`` takes the ``candidates`` but those in ``still`` (whose data do not
    move them) and returns those left out; a list of names is taken as given (the arm checks
    the names) with those of them in ``still``; anything else is a DataError naming the key."""
    if setting == "auto":
        return [j for j in candidates if j not in still], [j for j in candidates if j in still]
    if isinstance(setting, list) and all(isinstance(j, str) for j in setting):
        return list(setting), [j for j in setting if j in still]
    raise DataError(
        f'{where}: [{table}] joints must be "auto" or a list of joint names, got {setting!r}'
    )
