"""Auto-alignment from three-point contact (Ch. 2, Fig. 2.5): press, estimate, compensate, insert.

The math of the press and of the compensation motion is plain numpy on poses (:mod:`leafsystems.alignment.motions`:
R (3, 3), p (3,) in the world W, or Drake ``RigidTransform``); :class:`AlignmentSequencer` is the state machine that
drives the station's Cartesian / force interface (``fanuc.twist_command``, ``fanuc.wrench_command``,
``fanuc.compliance``; the force mode V = V_cmd + c ⊙ (W_cmd + W_env) of
:mod:`leafsystems.sensing.cartesian_controller`) through

    lead_in → press → estimate → backoff → reorient → feed → insert → done | failed

Frames (as :mod:`leafsystems.alignment.contact_model`): T is the TCP frame (origin O_P at the peg's end-face centre, z_T
out of the peg, into the hole); the peg frame P has z^P = −z_T and x^P the direction of the lateral force the hole puts
on the peg, at azimuth ψ in T (x^P = [cosψ, sinψ, 0]_T, y^P = [sinψ, −cosψ, 0]_T).  The hole frame H has its origin O_H
on the bore's rim circle (``chamfer`` below the top face) and z^H along the bore axis, out of the hole.

- *lead_in*: a scripted lead-through (the demonstrator, who knows where the hole is) has placed the peg above the
  wedge; the sequencer pushes it in with its press (F_x along −x^P, F_z along −z^P) aimed at the lead-through's
  azimuth, the tilt held compliantly (stiffness K about the TCP, realised through the rotational compliance), until
  the lateral and the axial F/T forces reach 90 % of the press (the peg rests in the wedge, not still sliding down).
- *press*: the skill takes over with its own press, aimed at the azimuth of the *measured* lateral force, held
  statically for ``press_settle_time``.
- *estimate*: the tilt command is swept up (away from the hole axis) at a few °/s.  Once the TCP has turned by
  ``slip_angle_deg`` the contacts slip at |f_t| = μ|f_n| (the model's fully mobilised friction; under a static press
  they do not).  While slipping, the press is re-aimed, ψ ← ψ − k·e, from the estimator's press error
  e = atan2(M_x, M_y) (``contact_model.press_azimuth_error``: a press off the hole's lean plane gives wrong tilts; e
  has the sign of the aiming error in T's ψ; ψ stays within ``max_reaim_deg`` of the azimuth measured at the press,
  since not every e is an aiming error; measured: ``docs/notes/alignment.md``); once |e| is small
  and ``reaim_period`` has passed since the last re-aim, the estimate of the short-window
  :class:`leafsystems.alignment.estimator.FtMisalignmentEstimator` is latched with the TCP pose of the same instant and
  turned into the hole in W (:func:`hole_in_world`).
- *backoff*: straight back along the peg axis by ``backoff_distance`` (Fig. 2.5 a→b).
- *reorient*: re-orient (the smallest rotation taking z_T to −ẑ^H) and re-position on the estimated hole axis,
  ``preapproach_height`` above the top face, in free space (Fig. 2.5 b→c; :func:`aligned_tcp_pose`).
- *feed*: straight down the axis at ``feed_speed`` until the F/T reads contact (Fig. 2.5 c→d).
- *insert*: hybrid force/velocity control: force mode with zero commanded wrench laterally and in tilt (the peg yields
  to the bore), velocity ``insert_speed`` along the axis with an axial force cap (V_z = v − c_z·F_resist), until the
  estimated depth reaches ``insertion_depth`` + ``depth_margin``.  If the peg jams (resisting force above
  ``jam_force``: a peg with tilt left stops where the chamfer meets the bore, ``docs/notes/alignment.md``) a tilt
  search turns it about the estimated y^P, θ(t) = A·sin(2πft), until the resisting force falls below half of
  ``jam_force``; the tilt reached is kept.
- *failed*: a filtered F/T force above ``force_limit`` during the compensation or the insertion, a phase timeout, no
  valid estimate, or a non-finite input (the commands then drop to zero: the arm holds still) — a non-finite wrench
  only once it has lasted longer than ``wrench_hold_time`` (default 0: at once), which the sequencer bridges with the
  last finite wrench (an F/T dropout; ``healthy`` 0 meanwhile).
"""

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from leafsystems.alignment.contact_model import PegHole
from leafsystems.alignment.estimator import ESTIMATE_LAYOUT
from leafsystems.alignment.motions import (aligned_tcp_pose, backoff_pose, hole_in_world, insertion_depth,
                                           lateral_force_azimuth, press_wrench_command, reaim_azimuth,
                                           tilt_hold_twist, tilt_search_rate, tilt_sweep_rate)
from leafsystems.common.checks import check_scalar
from leafsystems.common.se3 import exp_so3, pose_servo_twist, rotation_vector

__all__ = ["AlignmentConfig", "AlignmentSequencer", "PHASES", "SEQUENCER_RESULT_LAYOUT", "FAILURES"]

PHASES = ("lead_in", "press", "estimate", "backoff", "reorient", "feed", "insert", "done", "failed")
LEAD_IN, PRESS, ESTIMATE, BACKOFF, REORIENT, FEED, INSERT, DONE, FAILED = range(len(PHASES))
#: Why the sequencer failed (entry ``reason`` of the result output).
FAILURES = ("none", "force_limit", "timeout", "no_estimate", "bad_input")
#: Index of each entry of the sequencer's ``result`` output.
SEQUENCER_RESULT_LAYOUT = {"p_WH": slice(0, 3), "z_WH": slice(3, 6), "alpha": 6, "psi": 7, "reason": 8,
                           "peak_force": 9, "press_error": 10, "t_latch": 11, "R_WT": slice(12, 21),
                           "p_WT": slice(21, 24)}
_RESULT_SIZE = 24


@dataclass
class AlignmentConfig:
    """Parameters of the alignment skill (SI units; angles in degrees where the name says so)."""

    press_lateral_force: float = 30.0  # N along −x^P (Fig. 2.7)
    press_axial_force: float = 10.0  # N along −z^P
    force_compliance: float = 2e-4  # m/s per N, translational axes in contact (c·k·T ≲ 0.4, k ≈ 5e5 N/m: see
    # docs/notes/station.md)
    tilt_compliance: float = 0.1  # rad/s per N·m, rotational axes during the press
    tilt_stiffness: float = 20.0  # N·m/rad, compliant tilt hold about the TCP: soft enough for the contacts to slip
    # (docs/drake_facts.md)
    lead_in_timeout: float = 1.0  # s: the lead-in ends once the lateral and axial F/T forces reach 90 % of the press
    press_settle_time: float = 0.1  # s of static press before the sweep
    sweep_rate_deg: float = 4.0  # °/s, tilt command swept up during the estimate
    slip_angle_deg: float = 0.05  # ° the TCP must have turned since the sweep began: the contacts slip (small: the
    # symmetric three-point contact can give way before a larger turn; docs/notes/alignment.md)
    reaim_gain: float = 0.5  # k in ψ ← ψ − k·e (e exceeds the aim error while slipping: docs/notes/alignment.md)
    reaim_period: float = 0.06  # s between re-aims and from a re-aim to the latch (> the estimator window)
    reaim_tolerance_deg: float = 1.0  # |e| below which the press counts as aimed (tighter: longer sweeps, no better;
    # docs/notes/alignment.md)
    max_reaim_deg: float = 10.0  # ψ_cmd stays within this of the azimuth measured at the start of the press
    estimate_timeout: float = 2.5  # s
    backoff_distance: float = 0.025  # m along the peg axis
    preapproach_height: float = 0.004  # m above the estimated top face, on the estimated axis
    servo_gain: float = 30.0  # 1/s, pose servo of the free-space motions
    servo_max_speed: float = 0.1  # m/s
    servo_max_angular_speed: float = 0.8  # rad/s
    servo_position_tolerance: float = 5e-6  # m
    servo_angle_tolerance: float = 2e-5  # rad
    servo_timeout: float = 3.0  # s per free-space motion
    feed_speed: float = 0.02  # m/s along the axis
    contact_force: float = 1.5  # N (filtered |f|) that ends the feed
    insert_speed: float = 0.01  # m/s along the axis (faster exceeded force_limit where the chamfer meets the bore:
    # docs/notes/alignment.md)
    insert_force_cap: float = 25.0  # N: the axial velocity drops to zero at this resisting force
    jam_force: float = 12.0  # N resisting the insertion above which the tilt search runs (below half: it stops)
    search_amplitude_deg: float = 1.5  # tilt search θ(t) = A·sin(2πft) about the estimated y^P
    search_frequency: float = 1.0  # Hz
    insert_tilt_compliance: float = 0.4  # rad/s per N·m during the insertion (stiffer jammed: docs/notes/alignment.md)
    insertion_depth: float = 0.020  # m below the top face
    depth_margin: float = 0.0005  # m inserted beyond insertion_depth by the estimated depth
    insert_timeout: float = 8.0  # s (shorter stopped trials still inserting: docs/notes/alignment.md)
    force_limit: float = 45.0  # N, filtered F/T |f| that aborts the compensation or the insertion
    wrench_hold_time: float = 0.0  # s a non-finite wrench (an F/T dropout) is bridged by the last finite one (0: none)


def _abstract_pose():
    return AbstractValue.Make(RigidTransform())


class AlignmentSequencer(LeafSystem):
    """State machine of the alignment skill (module docstring) as a periodic discrete system.

    Inputs
    ------
    X_WTcp : abstract RigidTransform
        Measured TCP pose (station ``fanuc.X_WTcp``).
    wrench_tcp : (6,)
        F/T reading [τ; f] of the environment on the tool at the TCP, in T (station ``ft.wrench_tcp``), N·m, N.
    estimate : (8,)
        :class:`leafsystems.alignment.estimator.FtMisalignmentEstimator`'s output (``ESTIMATE_LAYOUT``).

    State (discrete)
    ----------------
    mode : (6,)
        [phase index, phase start time (s), press azimuth ψ_cmd in T (rad), time of the last re-aim (s), start time of
        the tilt search (s; NaN when not searching), azimuth measured at the start of the press (rad)].
    hold : (9,)
        Goal orientation R_WT (row-major) of the compliant tilt hold during lead_in / press / estimate.
    goal : (12,)
        Goal pose of the free-space motion: R_WT row-major (9), p_WT (3, m).
    hole : (24,)
        The ``result`` output (below).
    command : (19,)
        twist [ω; v] (6, rad/s, m/s, in T), wrench the tool exerts (6, N·m, N, in T), compliance (6), estimator
        hold (1).

    Outputs
    -------
    twist_command, wrench_command, compliance : (6,)
        To the station's ``fanuc.*`` inputs.
    hold : (1,)
        1 while the estimator should average (press and estimate phases), else 0.
    phase : (1,)
        Index into ``PHASES``.
    healthy : (1,)
        0 after an update whose wrench was not finite (held, or failing with ``bad_input``), else 1.
    result : (24,)
        ``SEQUENCER_RESULT_LAYOUT``: p_WH (3, m), z_WH (3), α̂, ψ̂ (rad; NaN until latched), failure code (index into
        ``FAILURES``), peak filtered |f| since the press (N), last press error (rad), latch time (s), and the TCP pose
        at the latch: R_WT (9, row-major), p_WT (3, m).

    With ``calibration=True`` the sequencer stops (``done``) at the end of the sweep without needing a valid
    estimate, latching only the time and the TCP pose: the calibration of Fig. 2.7 records the wrench itself.
    """

    def __init__(self, g: PegHole, config: AlignmentConfig, lead_in_psi: float, period: float = 1e-3,
                 calibration: bool = False):
        super().__init__()
        if not isinstance(g, PegHole):
            raise ValueError(f"g must be a PegHole, got {type(g).__name__}")
        self._g, self._cfg, self._calibration = g, config, bool(calibration)
        self._period = check_scalar("period", period, positive=True)
        self._lead_in_psi = check_scalar("lead_in_psi", lead_in_psi)
        self._pose = self.DeclareAbstractInputPort("X_WTcp", _abstract_pose())
        self._wrench = self.DeclareVectorInputPort("wrench_tcp", 6)
        self._estimate = self.DeclareVectorInputPort("estimate", 8)
        self._mode = self.DeclareDiscreteState(np.array([LEAD_IN, 0.0, lead_in_psi, 0.0, np.nan, lead_in_psi]))
        self._hold_R = self.DeclareDiscreteState(np.eye(3).ravel())
        self._goal = self.DeclareDiscreteState(np.concatenate([np.eye(3).ravel(), np.zeros(3)]))
        hole = np.full(_RESULT_SIZE, np.nan)
        hole[8:10] = 0.0
        self._hole = self.DeclareDiscreteState(hole)
        self._command = self.DeclareDiscreteState(19)
        cmd = self._command

        def port(name, sl):
            self.DeclareVectorOutputPort(name, sl.stop - sl.start,
                                         lambda c, o: o.SetFromVector(c.get_discrete_state(cmd).get_value()[sl]),
                                         prerequisites_of_calc={self.xd_ticket()})

        port("twist_command", slice(0, 6))
        port("wrench_command", slice(6, 12))
        port("compliance", slice(12, 18))
        port("hold", slice(18, 19))
        self.DeclareVectorOutputPort("phase", 1, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._mode).get_value()[:1]), prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("result", _RESULT_SIZE, self._calc_result,
                                     prerequisites_of_calc={self.xd_ticket()})
        self._initialised = self.DeclareDiscreteState(1)
        hold = check_scalar("config.wrench_hold_time", config.wrench_hold_time)
        if hold < 0:
            raise ValueError(f"config.wrench_hold_time must be >= 0 (s), got {hold}")
        self._hold_updates = int(np.floor(hold / self._period + 1e-9))
        self._w_last = self.DeclareDiscreteState(7)  # the last finite wrench (6), the updates it has been held (1)
        self._healthy = self.DeclareDiscreteState(np.ones(1))
        self.DeclareStateOutputPort("healthy", self._healthy)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)

    def _calc_result(self, context, output):
        hole = context.get_discrete_state(self._hole).get_value().copy()
        output.SetFromVector(hole)

    # -- the state machine --------------------------------------------------------------------------------------

    def _update(self, context, discrete_state):
        cfg, g = self._cfg, self._g
        t = context.get_time()
        phase, t0, psi_cmd, t_reaim, t_search, psi_press = context.get_discrete_state(self._mode).get_value()
        phase = int(phase)
        R_hold = context.get_discrete_state(self._hold_R).get_value().reshape(3, 3)
        goal = context.get_discrete_state(self._goal).get_value()
        X_WG = RigidTransform(RotationMatrix(goal[:9].reshape(3, 3)), goal[9:])
        hole = context.get_discrete_state(self._hole).get_value().copy()
        X_WT = self._pose.Eval(context)
        w = np.asarray(self._wrench.Eval(context), dtype=float)
        last = context.get_discrete_state(self._w_last).get_value()
        if np.all(np.isfinite(w)):
            discrete_state.set_value(self._healthy, [1.0])
            if self._hold_updates > 0:
                discrete_state.set_value(self._w_last, np.r_[w, 0.0])
        else:
            discrete_state.set_value(self._healthy, [0.0])
            if self._hold_updates > 0:
                discrete_state.set_value(self._w_last, np.r_[last[:6], last[6] + 1.0])
                if last[6] + 1.0 <= self._hold_updates:  # an F/T dropout: the last finite wrench stands in
                    w = last[:6].copy()
        est = np.asarray(self._estimate.Eval(context), dtype=float)
        if context.get_discrete_state(self._initialised).get_value()[0] == 0:
            R_hold = X_WT.rotation().matrix()
            discrete_state.set_value(self._initialised, [1.0])
        command = np.zeros(19)
        new_phase, reason = phase, 0
        pose_ok = np.all(np.isfinite(X_WT.GetAsMatrix4()))
        if phase in (DONE, FAILED):
            discrete_state.set_value(self._command, command)
            return
        if not (pose_ok and np.all(np.isfinite(w))):
            new_phase, reason = FAILED, FAILURES.index("bad_input")
        f_norm = float(np.linalg.norm(w[3:]))
        if phase != LEAD_IN and new_phase != FAILED:
            hole[9] = max(hole[9], f_norm)
        if np.isfinite(est[ESTIMATE_LAYOUT["press_error"]]):
            hole[10] = est[ESTIMATE_LAYOUT["press_error"]]
        elapsed = t - t0
        R_WT = X_WT.rotation().matrix() if pose_ok else np.eye(3)
        c_f, c_r = cfg.force_compliance, cfg.tilt_compliance

        def press(psi):
            command[6:12] = press_wrench_command(psi, cfg.press_lateral_force, cfg.press_axial_force)
            command[12:18] = [c_r, c_r, c_r, c_f, c_f, c_f]
            command[0:3] = tilt_hold_twist(R_WT, R_hold, cfg.tilt_stiffness, c_r)

        if new_phase == FAILED:
            pass
        elif phase == LEAD_IN:
            press(self._lead_in_psi)
            # both forces: the lateral one is there while the side contact's friction alone still holds the axial
            # press and the peg slides down the bore, before the end-face contact (docs/notes/alignment.md)
            if (np.linalg.norm(w[3:5]) >= 0.9 * cfg.press_lateral_force
                    and -w[5] >= 0.9 * cfg.press_axial_force):
                new_phase, psi_cmd = PRESS, lateral_force_azimuth(w)
                psi_press = psi_cmd
            elif elapsed > cfg.lead_in_timeout:
                new_phase, reason = FAILED, FAILURES.index("timeout")
        elif phase == PRESS:
            press(psi_cmd)
            command[18] = 1.0
            if elapsed >= cfg.press_settle_time:
                new_phase, t_reaim = ESTIMATE, t
                X_WG = X_WT  # the orientation at the start of the sweep, to detect slip
        elif phase == ESTIMATE:
            R_hold = R_hold @ exp_so3(tilt_sweep_rate(psi_cmd, np.radians(cfg.sweep_rate_deg)) * self._period)
            press(psi_cmd)
            command[18] = 1.0
            e = est[ESTIMATE_LAYOUT["press_error"]]
            turned = np.linalg.norm(rotation_vector(X_WG.rotation().matrix().T @ R_WT))
            slipping = turned >= np.radians(cfg.slip_angle_deg) and np.isfinite(e)
            settled = t - t_reaim >= cfg.reaim_period
            aimed = slipping and abs(e) <= np.radians(cfg.reaim_tolerance_deg)
            if slipping and settled and not aimed:
                psi_cmd = reaim_azimuth(psi_cmd, e, cfg.reaim_gain, psi_press, np.radians(cfg.max_reaim_deg))
                t_reaim = t
            elif aimed and settled and self._calibration:
                hole[11], hole[12:21], hole[21:24] = t, R_WT.ravel(), X_WT.translation()
                new_phase = DONE
            elif aimed and settled and est[ESTIMATE_LAYOUT["valid"]] > 0.5:
                alpha, psi = est[ESTIMATE_LAYOUT["alpha"]], est[ESTIMATE_LAYOUT["psi"]]
                p_WH, z_WH = hole_in_world(X_WT, alpha, psi, g)
                hole[0:3], hole[3:6], hole[6], hole[7] = p_WH, z_WH, alpha, psi
                hole[11], hole[12:21], hole[21:24] = t, R_WT.ravel(), X_WT.translation()
                X_WG = backoff_pose(X_WT, cfg.backoff_distance)
                new_phase = BACKOFF
            if new_phase == ESTIMATE and elapsed > cfg.estimate_timeout:
                new_phase, reason = FAILED, FAILURES.index("no_estimate")
        elif phase in (BACKOFF, REORIENT):
            command[0:6] = pose_servo_twist(X_WT, X_WG, cfg.servo_gain, cfg.servo_max_speed,
                                            cfg.servo_max_angular_speed)
            e_p = np.linalg.norm(X_WG.translation() - X_WT.translation())
            e_r = np.linalg.norm(rotation_vector(R_WT.T @ X_WG.rotation().matrix()))
            if e_p < cfg.servo_position_tolerance and e_r < cfg.servo_angle_tolerance:
                if phase == BACKOFF:
                    X_WG = aligned_tcp_pose(R_WT, hole[0:3], hole[3:6], g.chamfer + cfg.preapproach_height)
                    new_phase = REORIENT
                else:
                    new_phase = FEED
            elif elapsed > cfg.servo_timeout:
                new_phase, reason = FAILED, FAILURES.index("timeout")
        elif phase == FEED:
            command[5] = cfg.feed_speed
            depth = insertion_depth(X_WT.translation(), hole[0:3] + g.chamfer * hole[3:6], hole[3:6])
            if f_norm > cfg.contact_force or depth > 0.0:
                new_phase = INSERT
            elif elapsed > cfg.servo_timeout:
                new_phase, reason = FAILED, FAILURES.index("timeout")
        elif phase == INSERT:
            c_z = cfg.insert_speed / cfg.insert_force_cap
            c_i = cfg.insert_tilt_compliance
            command[5] = cfg.insert_speed
            command[12:18] = [c_i, c_i, c_i, c_f, c_f, c_z]
            resisting = -w[5]
            if np.isnan(t_search) and resisting > cfg.jam_force:
                t_search = t
            elif not np.isnan(t_search) and resisting < 0.5 * cfg.jam_force:
                t_search = np.nan
            if not np.isnan(t_search):
                command[0:3] = tilt_search_rate(hole[7], t - t_search, np.radians(cfg.search_amplitude_deg),
                                                cfg.search_frequency)
            depth = insertion_depth(X_WT.translation(), hole[0:3] + g.chamfer * hole[3:6], hole[3:6])
            if depth >= cfg.insertion_depth + cfg.depth_margin:
                new_phase = DONE
                command[:] = 0.0
            elif elapsed > cfg.insert_timeout:
                new_phase, reason = FAILED, FAILURES.index("timeout")
        if phase >= BACKOFF and new_phase != FAILED and f_norm > cfg.force_limit:
            new_phase, reason = FAILED, FAILURES.index("force_limit")
        if new_phase == FAILED:
            command[:] = 0.0
            hole[8] = reason
        if new_phase != phase:
            t0 = t
        discrete_state.set_value(self._mode, [new_phase, t0, psi_cmd, t_reaim, t_search, psi_press])
        discrete_state.set_value(self._hold_R, R_hold.ravel())
        discrete_state.set_value(self._goal, np.concatenate([X_WG.rotation().matrix().ravel(), X_WG.translation()]))
        discrete_state.set_value(self._hole, hole)
        discrete_state.set_value(self._command, command)


