"""Velocity and acceleration limits enforced on every command.

Defaults are Pepper's ALMotion move-config defaults; the upper bounds are the
values Pepper accepts at most (MaxVelXY ≤ 0.55 m/s, MaxAccXY ≤ 0.55 m/s²,
MaxVelTheta ≤ 2.0 rad/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from legibot_jax.errors import InputError
from legibot_jax.types import check_kinematics

#: Pepper's hard bounds: name → (default, maximum allowed).
PEPPER_BOUNDS = {
    "max_speed": (0.35, 0.55),  # m/s, MaxVelXY
    "max_accel": (0.3, 0.55),  # m/s², MaxAccXY
    "max_omega": (1.0, 2.0),  # rad/s, MaxVelTheta
    "max_alpha": (0.75, 3.0),  # rad/s², MaxAccTheta
}


@dataclass(frozen=True)
class RobotLimits:
    """Command limits of a base.

    Attributes:
        max_speed: Linear speed bound ‖(vx, vy)‖, m/s.
        max_accel: Linear acceleration bound, m/s².
        max_omega: Yaw-rate bound, rad/s.
        max_alpha: Yaw acceleration bound, rad/s².
        kinematics: "holonomic" (vx, vy, ω) or "unicycle" (v, ω; vy is always 0).
    """

    max_speed: float = PEPPER_BOUNDS["max_speed"][0]
    max_accel: float = PEPPER_BOUNDS["max_accel"][0]
    max_omega: float = PEPPER_BOUNDS["max_omega"][0]
    max_alpha: float = PEPPER_BOUNDS["max_alpha"][0]
    kinematics: str = "holonomic"

    def __post_init__(self):
        for name, (_, hi) in PEPPER_BOUNDS.items():
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 < v <= hi):
                raise InputError(f"limits.{name}", f"a number in (0, {hi}]", v)
        check_kinematics(self.kinematics, "limits.kinematics")

    def clamp(self, cmd: tuple[float, float, float], prev: tuple[float, float, float], dt: float
              ) -> tuple[float, float, float]:
        """Clamp a robot-frame command (vx, vy, ω) to the speed and acceleration limits.

        The linear part is scaled to ‖v‖ ≤ max_speed, then the change from
        ``prev`` is limited to max_accel·dt (as a vector); ω likewise with
        max_omega and max_alpha·dt. Non-finite inputs become 0.

        Args:
            cmd: Requested (vx, vy, ω), m/s, m/s, rad/s.
            prev: The previous command actually sent.
            dt: Time since ``prev``, s.

        Returns:
            The clamped (vx, vy, ω).
        """
        vx, vy, wz = (float(c) if math.isfinite(c) else 0.0 for c in cmd)
        pvx, pvy, pwz = prev
        if self.kinematics == "unicycle":
            vy = 0.0
        s = math.hypot(vx, vy)
        if s > self.max_speed:
            vx, vy = vx * self.max_speed / s, vy * self.max_speed / s
        dvx, dvy = vx - pvx, vy - pvy
        dv = math.hypot(dvx, dvy)
        dv_max = self.max_accel * dt
        if dv > dv_max:
            vx, vy = pvx + dvx * dv_max / dv, pvy + dvy * dv_max / dv
        wz = max(-self.max_omega, min(self.max_omega, wz))
        dw_max = self.max_alpha * dt
        wz = max(pwz - dw_max, min(pwz + dw_max, wz))
        return vx, vy, wz
