"""The robot: geometry from a robot file, inverse and forward kinematics (Rust core)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cableref import _core
from cableref.base.arrays import F64, as_f64, check_shape, pose6
from cableref.base.errors import ConfigError, InputError
from cableref.base.files import MAX_INPUT_BYTES, read_input_text


@dataclass(frozen=True)
class IkDetails:
    """Everything IK knows about one pose (arrays over cables, points in H_O, m and rad)."""

    lengths: F64
    free_lengths: F64
    swivel_angles: F64
    wrap_angles: F64
    leave_points: F64
    platform_points: F64
    directions: F64
    within_limits: bool


@dataclass(frozen=True)
class FkSolution:
    """A converged forward-kinematics solve."""

    pose: F64
    iterations: int
    residual_rms_m: float


class Robot:
    """A cable-driven parallel robot (docs/DESIGN.md robot file); immutable."""

    def __init__(self, core: _core.Robot) -> None:
        self._core = core

    @classmethod
    def from_toml(cls, path: str | Path) -> Robot:
        """Load and validate a robot file; errors name the file and the field."""
        p = Path(path)
        text = read_input_text(p, "robot file")
        try:
            return cls.from_toml_str(text)
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from None

    @classmethod
    def from_toml_str(cls, text: str) -> Robot:
        """Parse and validate robot-file text (docs/DESIGN.md); ``ConfigError`` naming the field."""
        if len(text) > MAX_INPUT_BYTES:
            # The size limit of every input file, before any parsing (memory; see base.files).
            raise ConfigError(f"robot file: larger than {MAX_INPUT_BYTES // 1_000_000} MB")
        return cls(_core.Robot.from_toml_str(text))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Robot:
        """Build from the structure of :meth:`to_dict` (arrays per cable)."""
        try:
            ws = d.get("workspace")
            return cls(
                _core.Robot.from_parts(
                    str(d.get("name", "robot")),
                    as_f64(d["base"], "base", finite=False),
                    as_f64(d["platform"], "platform", finite=False),
                    as_f64(d["pulley_radius"], "pulley_radius", finite=False),
                    as_f64(d["pulley_axis"], "pulley_axis", finite=False),
                    as_f64(d["pulley_ref"], "pulley_ref", finite=False),
                    as_f64(d["length_limits"], "length_limits", finite=False),
                    None if ws is None else as_f64(ws[0], "workspace.min", finite=False),
                    None if ws is None else as_f64(ws[1], "workspace.max", finite=False),
                    d.get("mass"),
                )
            )
        except KeyError as exc:
            raise ConfigError(f"robot: missing {exc.args[0]}") from None

    def to_dict(self) -> dict[str, Any]:
        """Per-cable arrays (copies), to modify and pass to :meth:`from_dict`."""
        return {
            "name": self.name,
            "base": self.base,
            "platform": self.platform,
            "pulley_radius": self.pulley_radius,
            "pulley_axis": self.pulley_axis,
            "pulley_ref": self.pulley_ref,
            "length_limits": self.length_limits,
            "workspace": self.workspace,
            "mass": self.mass,
        }

    # --- geometry -------------------------------------------------------------------------------
    @property
    def name(self) -> str:
        return self._core.name

    @property
    def n_cables(self) -> int:
        return self._core.n_cables

    @property
    def mass(self) -> float | None:
        return self._core.mass

    @property
    def base(self) -> F64:
        """`A_i` in H_O, (m, 3)."""
        return self._core.base

    @property
    def platform(self) -> F64:
        """`b_i` in H_P, (m, 3)."""
        return self._core.platform

    @property
    def pulley_radius(self) -> F64:
        return self._core.pulley_radius

    @property
    def pulley_axis(self) -> F64:
        return self._core.pulley_axis

    @property
    def pulley_ref(self) -> F64:
        return self._core.pulley_ref

    @property
    def length_limits(self) -> F64:
        """(m, 2) allowed lengths, m."""
        return self._core.length_limits

    @property
    def workspace(self) -> tuple[F64, F64] | None:
        w = self._core.workspace
        return None if w is None else (np.array(w[0]), np.array(w[1]))

    def __repr__(self) -> str:
        return f"Robot(name={self.name!r}, n_cables={self.n_cables})"

    # --- kinematics -----------------------------------------------------------------------------
    def ik(self, poses: ArrayLike) -> F64:
        """Cable lengths of a pose ``(6,)`` -> ``(m,)`` or of poses ``(N, 6)`` -> ``(N, m)``."""
        # A float64 array of finite values goes straight to the core (about a third of a
        # microsecond for one pose); anything else is converted and checked here first.
        out = self._core.ik_fast(poses)
        if out is not None:
            return out
        x = check_shape(as_f64(poses, "poses"), "poses", (6,), (None, 6))
        if x.ndim == 1:
            return self._core.ik(x)
        return self._core.ik_batch(x)

    def ik_details(self, pose: ArrayLike) -> IkDetails:
        """Lengths, swivel and wrap angles, leave points and unit directions of one pose."""
        d: dict[str, Any] = self._core.ik_details(pose6(pose))
        return IkDetails(**d)

    def structure_matrix(self, pose: ArrayLike) -> F64:
        """The structure (wrench) matrix ``(6, m)``: column i is ``[u_i; (R b_i) x u_i]``."""
        return self._core.structure_matrix(pose6(pose))

    def fk_solve(
        self,
        lengths: ArrayLike,
        guess: ArrayLike | None = None,
        *,
        max_iterations: int = 100,
        max_residual: float = 1e-6,
    ) -> FkSolution:
        """Forward kinematics with its iterations and RMS residual (m)."""
        lengths_a = check_shape(as_f64(lengths, "lengths"), "lengths", (self.n_cables,))
        g = None if guess is None else pose6(guess, "guess")
        if max_iterations < 1:
            raise InputError(f"max_iterations: must be >= 1, got {max_iterations}")
        if not max_residual > 0:
            raise InputError(f"max_residual: must be > 0, got {max_residual}")
        pose, it, res = self._core.fk(lengths_a, g, max_iterations, 1e-12, max_residual)
        return FkSolution(pose=pose, iterations=it, residual_rms_m=res)

    def fk(self, lengths: ArrayLike, guess: ArrayLike | None = None, **kwargs: Any) -> F64:
        """The pose ``(6,)`` whose IK gives ``lengths`` (least squares), from ``guess``."""
        return self.fk_solve(lengths, guess, **kwargs).pose

    def limit_violation(self, lengths: ArrayLike) -> tuple[int, float] | None:
        """The first cable outside its length limits as ``(cable, length)``, or None."""
        a = check_shape(as_f64(lengths, "lengths"), "lengths", (self.n_cables,))
        return self._core.limit_violation(a)
