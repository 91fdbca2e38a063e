"""The scripted expert of the demonstrations (dissertation Sec. 3.2): its phase, pivot and twist law in plain numpy
(the LeafSystem that runs it is :class:`leafsystems.admittance.demonstrator.ScriptedDemonstrator`).

A person sees the parts: the expert knows the peg's pose in the hole frame (privileged; the learned controller never
gets it — it is trained on the recorded wrench/twist pairs only) and uses it for two things only, the phase and the
pivot below; its motion is a reaction to the measured wrench.  It is phase-aware because a rotation *with* the
measured moment about the TCP turns a tilted peg the wrong way both at the chamfer and in the wedge at the bore mouth,
where the moment about the TCP is the chamfer's push on the *high* rim (``docs/drake_facts.md``; measured:
``docs/notes/admittance.md``):

- chamfer phase (the peg's lowest rim point not yet inside the bore below the chamfer, :func:`insertion_phase`):
  comply laterally, ``v_xy = a_f f_xy`` (slides along the chamfer towards the axis), and *hold* the orientation;
- bore phase: comply about the high rim point q (the rim point opposite the lowest one, the chamfer contact of the
  wedge): ``τ_q = τ − q × f``, ``ω_xy = a_m τ_q,xy − k_θ θ_xy``, ``v_xy = a_f f_xy + (ω × (−q))_xy`` — a remote-centre
  compliance at the contact, which lifts the low side off the wall and straightens the peg; ``k_θ`` (default 0) adds a
  visual straightening towards upright, not used for the data set because what the expert does by sight no
  wrench-to-twist map can learn;
- axially in both phases the feed of Sec. 3.4 at the operator's own pace, ``v_z = max{0, s (1 − F_z/20)}``, ω_z = 0.

The gains stay inside the sampled-data limits of the station's loop (a·K_s·T ≲ 0.4, ``docs/drake_facts.md``).

Person-like variability (:func:`sample_operator`): each demonstration draws its own feed speed s, gains a_f, a_m, k_θ
(log-uniform around the nominal) and a hand tremor — first-order low-passed white noise on the commanded twist.

Conventions: those of :mod:`leafsystems.admittance.gmr` — wrench ``[τ; f]`` of the environment on the peg about the
TCP in the tool frame T (+z_T along the peg axis into the hole), twist ``[ω; v]`` of the TCP in T.
"""

from dataclasses import dataclass, replace

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix

__all__ = ["CHAMFER", "BORE", "OperatorStyle", "sample_operator", "tilt_vector", "insertion_phase",
           "lowest_rim_direction", "force_pivot", "demonstrator_twist"]


CHAMFER, BORE = 0, 1



@dataclass
class OperatorStyle:
    """One demonstrator's way of inserting (SI units; the gains act on the wrench ``[τ; f]`` in T).

    Attributes
    ----------
    speed : feed speed s (m/s) of ``v_z = max{0, s (1 − F_z/stop_force)}``.  stop_force : F_stop (N).
    lateral_compliance : a_f (m/s per N).  rotational_compliance : a_m (rad/s per N·m), bore phase only.
    align_gain : k_θ (1/s), the visual straightening in the bore phase (0: none).
    pivot : the bore-phase compliance centre: "high_rim" (the high rim point, from the peg's pose: privileged),
        "tcp", or "force" (the rim point r·s·f̂_xy along the measured lateral force, s = ``pivot_sign``: the wrench only).
    phase_from : "pose" (the lowest rim point inside the bore: privileged) or "depth" (the TCP deeper than
        ``bore_depth`` below the top face: what a person sees).
    tremor_angular, tremor_linear : standard deviation of the hand tremor on ω_xy (rad/s) and v_xy (m/s).
    tremor_time_constant : its low-pass time constant (s).
    """

    speed: float = 0.009
    stop_force: float = 20.0
    lateral_compliance: float = 4e-4
    rotational_compliance: float = 0.3
    align_gain: float = 0.0
    tremor_angular: float = 2e-3
    tremor_linear: float = 5e-5
    tremor_time_constant: float = 0.03
    pivot: str = "high_rim"
    pivot_sign: float = 1.0
    phase_from: str = "pose"
    bore_depth: float = 1e-3  # m

    def __post_init__(self):
        for name in ("speed", "stop_force", "lateral_compliance", "rotational_compliance", "align_gain",
                     "tremor_angular", "tremor_linear", "tremor_time_constant"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"OperatorStyle.{name} must be finite and ≥ 0, got {v}")
        if self.pivot not in ("tcp", "high_rim", "force"):
            raise ValueError(f"OperatorStyle.pivot must be 'tcp', 'high_rim' or 'force', got {self.pivot!r}")
        if self.phase_from not in ("pose", "depth"):
            raise ValueError(f"OperatorStyle.phase_from must be 'pose' or 'depth', got {self.phase_from!r}")
        if self.stop_force <= 0:
            raise ValueError(f"OperatorStyle.stop_force must be > 0, got {self.stop_force}")



def sample_operator(rng: np.random.Generator, nominal: OperatorStyle = OperatorStyle(),
                    spread: float = 0.3) -> OperatorStyle:
    """A person-like variation of ``nominal``: speed and every gain scaled by exp(U[−spread, spread]).

    The speed is capped at 0.01 m/s (the feed law's cap of Sec. 3.4); the tremor level is scaled alike.
    """
    if not (np.isfinite(spread) and spread >= 0):
        raise ValueError(f"spread must be finite and ≥ 0, got {spread}")
    f = np.exp(rng.uniform(-spread, spread, 5))
    return replace(nominal, speed=min(0.01, nominal.speed * f[0]),
                   lateral_compliance=nominal.lateral_compliance * f[1],
                   rotational_compliance=nominal.rotational_compliance * f[2], align_gain=nominal.align_gain * f[3],
                   tremor_angular=nominal.tremor_angular * f[4], tremor_linear=nominal.tremor_linear * f[4])



def tilt_vector(R_HT: RotationMatrix, R_HT_upright: RotationMatrix) -> np.ndarray:
    """The peg's tilt θ (3,): rotation vector of ``R_HT R_HT_uprightᵀ`` (upright → current), expressed in T (rad)."""
    aa = (R_HT @ R_HT_upright.inverse()).ToAngleAxis()
    return R_HT.inverse() @ (aa.angle() * aa.axis())



def lowest_rim_direction(R_HT: RotationMatrix) -> np.ndarray:
    """Unit vector u_T (3,) in the end face (T coordinates) toward its lowest rim point (−z_H projected); 0 if level."""
    down_T = R_HT.inverse() @ np.array([0.0, 0.0, -1.0])
    u = np.array([down_T[0], down_T[1], 0.0])
    n = np.linalg.norm(u)
    return u / n if n > 1e-12 else np.zeros(3)



def force_pivot(w_T: np.ndarray, peg_radius: float, sign: float = 1.0, min_force: float = 0.5) -> np.ndarray | None:
    """The rim point q = r·s·f̂_xy (3,) in T along the measured lateral force (None below ``min_force`` N)."""
    f = np.asarray(w_T, float)[3:5]
    n = np.linalg.norm(f)
    return None if n < min_force else np.r_[peg_radius * sign * f / n, 0.0]


def insertion_phase(X_HT: RigidTransform, peg_radius: float, bore_radius: float, chamfer: float,
                    tip_chamfer: float = 0.0) -> int:
    """:data:`BORE` once the peg's lowest full-radius rim point is inside the bore below the chamfer, else
    :data:`CHAMFER`.

    X_HT : pose of the TCP (end-face centre, z_T along the peg axis into the hole) in the hole frame H (z up, origin
    on the top face's bore axis).  The lowest full-radius rim point is ``p_HT + R_HT (r u − w e_z)`` with u the unit
    vector in the end face along the projection of −z_H and w the peg's ``tip_chamfer`` (its side starts w behind the
    tip); it is "in the bore" when it is deeper than ``chamfer`` and within ``bore_radius`` of the axis (to 0.1 mm: it
    touches the wall there).
    """
    R = X_HT.rotation()
    p = X_HT.translation() + R @ (peg_radius * lowest_rim_direction(R) - np.array([0.0, 0.0, tip_chamfer]))
    inside = np.hypot(p[0], p[1]) <= bore_radius + 1e-4
    return BORE if (p[2] <= -chamfer and inside) else CHAMFER



def demonstrator_twist(style: OperatorStyle, phase: int, w_T: np.ndarray, theta_T: np.ndarray,
                       tremor: np.ndarray, pivot_T=None) -> np.ndarray:
    """The expert's twist command ``[ω; v]`` (6,) in T for the wrench ``w_T`` (6,) (module docstring).

    theta_T (3,): tilt in T (rad), used in the bore phase only.  tremor (6,): added to the ω_xy, v_xy components.
    pivot_T (3,) : the point q (in T) the bore-phase rotational compliance acts about (default the TCP): the moment
    about q, ``τ_q = τ − q × f``, drives ``ω = a_m τ_q``, and the TCP moves with the rotation about q,
    ``v += ω × (−q)``.
    """
    w_T = np.asarray(w_T, float)
    V = np.zeros(6)
    V[3:5] = style.lateral_compliance * w_T[3:5]
    if phase == BORE:
        q = np.zeros(3) if pivot_T is None else np.asarray(pivot_T, float)
        tau_q = w_T[:3] - np.cross(q, w_T[3:])
        V[0:2] = style.rotational_compliance * tau_q[0:2] - style.align_gain * np.asarray(theta_T, float)[:2]
        V[3:5] += np.cross(V[:3], -q)[:2]
    V[5] = max(0.0, style.speed * (1.0 + w_T[5] / style.stop_force))
    V[[0, 1, 3, 4]] += np.asarray(tremor, float)[[0, 1, 3, 4]]
    return V
