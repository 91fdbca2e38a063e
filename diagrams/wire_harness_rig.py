"""The wire-harness cell (Ch. 6, Fig. 6.19): the rope-tracking rig (:mod:`diagrams.rope_tracking_rig`) with fixtures on
the board (:mod:`models.wire_board`), two point hands (hand 0 holds the wire's connector end, link 0, hand 1 routes
it) and the SPR observer on the overhead camera's cloud, started from its first cloud.

One trial (:func:`harness_trial`) routes the wire into the fixtures in order.  Each placement is planned from the
observer's estimate only: the node whose arc length from the last seated fixture is ``1 + allowance`` times the
span's length as carried (:func:`_placement`) is grasped where the estimate puts it (the hand closes on the
simulated wire's nearest link there, or on nothing: :meth:`_Cell.carry`), lifted over the posts, carried above the
slot (``seat_bias`` across it, away from the side the incoming wire comes from) and lowered into it.  After it settles
the estimate is checked (:func:`leafsystems.deformable.harness.assess`): the fixture seated, its incoming span not
loose.  A failed check is redone (``max_redos``): a loose span is first pulled out (the node in the slot lifted and
laid down the excess length further along the route), then the placement is planned again from the new estimate.  An
estimate whose node 0 has left the connector hand (the tracker slid along the wire) restarts the observer from the
cloud (:meth:`_Cell.estimate`).  Planted failures (``plant``: ``("drop", j)``, the wire laid ``drop_offset`` beside
fixture j; ``("slack", j)``, the node ``slack_length`` further along taken to fixture j) are made in the first
placement of fixture j only.  Every check is scored against the same verdicts on the simulated rope (the truth).
"""

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from diagrams.rope_tracking_rig import make_rope_tracking_rig
from leafsystems.deformable.harness import HarnessVerdict, assess, node_at_arc, passage
from leafsystems.deformable.initialization import initial_nodes
from leafsystems.deformable.observer import ObserverParams, VirtualRopeParams
from leafsystems.deformable.perception import CloudCorruption, PerceptionConfig
from models.rope import RopeSpec, straight_rope_pose
from models.wire_board import BoardLayout, FixtureSpec, add_fixtures, random_layout

__all__ = ["HarnessConfig", "harness_trial", "PLANTS"]

PLANTS = ("none", "drop", "slack")


@dataclass
class HarnessConfig:
    """The cell and the routing skill (m, s, m/s)."""

    fixtures: int = 4
    spacing: list[float] = field(default_factory=lambda: [0.13, 0.17])  # x step between fixtures
    lateral: list[float] = field(default_factory=lambda: [0.05, 0.10])  # |y| of a fixture off the connector's line
    # the route (connector → last fixture) at most this fraction of the wire's length: the wire reaches the last
    # fixture with length to spare (why: docs/notes/deformable.md, "Wire-harness assembly")
    max_route_fraction: float = 0.8
    anchor: list[float] = field(default_factory=lambda: [-0.45, 0.0])
    fixture: FixtureSpec = field(default_factory=FixtureSpec)
    time_step: float = 1e-3
    n_links: int = 50
    bending_stiffness: float = 0.005  # N·m/rad: the limp rope of the rope scenarios
    voxel_size: float = 0.012
    allowance: float = 0.02  # the length routed into a span beyond its carried length (fraction, _placement)
    lift: float = 0.02  # height above the posts' tops a carried node travels at
    speed: float = 0.12
    settle: float = 0.6
    seat_tolerance: float = 0.012  # the estimate's passage within this of a slot centre: seated
    # a span longer than this times its straight distance: loose (the choice: docs/notes/deformable.md)
    slack_ratio: float = 1.2
    max_redos: int = 2
    drop_offset: float = 0.045  # a planted drop: laid this far beside the slot (across its axis)
    slack_length: float = 0.10  # a planted slack: this much more wire taken into the span
    pull_fraction: float = 0.8  # a loose span's redo first pulls this fraction of its estimated excess out
    em_iterations: int = 8
    tension_sample: float = 0.01  # s between the readings of the rope's tension (a break above its limit fails)
    capture: float = 0.015  # m: a hand closing farther than this from every link of the wire holds nothing
    # m: an estimate whose node 0 is farther than this from the connector hand (which holds link 0) has slid along
    # the wire; the observer is started again from the current cloud (_Cell.estimate; docs/notes/deformable.md)
    restart_distance: float = 0.02
    # m: each fixture's wire is laid this far across its slot from the centre, away from the side its incoming wire
    # comes from (half the slot's clearance): the wire hanging from the hand to the previous route point then passes the
    # near post beside it instead of over its top (docs/notes/deformable.md)
    seat_bias: float = 0.0015


def _observer(cfg: HarnessConfig) -> ObserverParams:
    base = ObserverParams(rope=VirtualRopeParams(table_height=0.0), reacquire=True)
    return replace(base, spr=replace(base.spr, max_iter=cfg.em_iterations))


class _Cell:
    """One trial's simulator, rig and the hands' routines."""

    def __init__(self, cfg: HarnessConfig, layout: BoardLayout, meshcat=None):
        from pydrake.systems.analysis import Simulator

        self.cfg, self.layout = cfg, layout
        W = np.array([[0.0, layout.anchor[0], layout.anchor[1], 0.006]])
        pcfg = PerceptionConfig(voxel_size=cfg.voxel_size, corruption=CloudCorruption())
        self.params = _observer(cfg)
        rig = make_rope_tracking_rig(W, cfg.time_step, cfg.n_links, cfg.bending_stiffness, pcfg, self.params,
                                     meshcat, point_handles=2, scene=lambda plant: add_fixtures(plant, layout))
        self.rig = rig
        self.sim = Simulator(rig.diagram)
        root = self.sim.get_mutable_context()
        self.pc = rig.plant.GetMyMutableContextFromRoot(root)
        self.spec = rig.rope.spec
        straight_rope_pose(rig.plant, self.pc, rig.rope, [layout.anchor[0], layout.anchor[1], self.spec.radius + 1e-3])
        rig.handles.reset(self.pc)
        rig.handles.grasp(self.pc, 0, 0)  # the connector
        self._start_observer()
        self.obs_ctx = rig.observer.GetMyContextFromRoot(root)
        self.sim.Initialize()
        self.max_tension = 0.0
        self.misses = 0  # carries whose hand closed on no wire
        self.restarts = 0  # estimates found slid along the wire, the observer started again from the cloud

    def advance(self, t: float) -> None:
        """Simulates to ``t``, the rope's largest joint tension read every ``tension_sample`` s on the way."""
        t_now = self.pc.get_time()
        for tt in np.append(np.arange(t_now + self.cfg.tension_sample, t, self.cfg.tension_sample), t):
            if tt <= self.pc.get_time():
                continue
            self.sim.AdvanceTo(float(tt))
            T = float(self.rig.rope.measure(self.rig.plant, self.pc).tension.max())
            self.max_tension = max(self.max_tension, T)

    def _start_observer(self) -> None:
        """The observer (re)started from the nodes found in the current cloud alone (node 0 the wire's end nearer the
        connector)."""
        root = self.sim.get_mutable_context()
        Y = self.rig.cloud.cloud_array(self.rig.cloud.GetMyContextFromRoot(root))[0]
        x0 = initial_nodes(Y, self.cfg.n_links, self.spec.link_length,
                           first_end_near=[*self.layout.anchor, 0.0], surface_offset=self.spec.radius)
        self.rig.observer.reset(self.rig.observer.GetMyMutableContextFromRoot(root), x0)

    def _next_frame(self) -> np.ndarray:
        t = self.pc.get_time()
        self.advance(math.ceil(t / self.params.period + 1e-9) * self.params.period + 1e-6)
        return self.rig.observer.GetOutputPort("node_positions").Eval(self.obs_ctx).reshape(-1, 3).copy()

    def estimate(self) -> np.ndarray:
        """The observer's nodes (N, 3) after its next frame.  The skill knows where its connector hand holds link 0:
        an estimate whose node 0 is more than ``restart_distance`` from that hand has slid along the wire, and the
        observer is started again from the current cloud (as it was at the start, :meth:`_start_observer`) and the
        next frame taken."""
        X = self._next_frame()
        if np.linalg.norm(X[0] - self.rig.handles.position(self.pc, 0)) > self.cfg.restart_distance:
            self.restarts += 1
            self._start_observer()
            X = self._next_frame()
        return X

    def truth(self) -> np.ndarray:
        return self.rig.rope.link_centres(self.rig.plant, self.pc)

    def carry(self, X: np.ndarray, n: int, target_xy) -> bool:
        """Hand 1 closes where the estimate X puts node n, takes the wire there over the posts to above
        ``target_xy`` and down onto the board; lets go; settles.  The link it holds is the simulated wire's nearest
        to that point (a hand closes on what is there); none within ``capture`` is a miss (returns False, nothing
        moves).  It rises on its way (at the carrying height 60 % of the horizontal distance across): a node lifted
        straight up off a straight wire would pull it taut against the connector or the last fixture."""
        h, cfg, z0 = self.rig.handles, self.cfg, self.spec.radius + 1e-3
        if not np.all(np.isfinite(target_xy)):
            raise ValueError(f"target_xy must be finite, got {target_xy!r}")
        d = np.linalg.norm(self.truth() - X[int(n)], axis=1)
        if d.min() > cfg.capture:
            self.misses += 1
            return False
        h.grasp(self.pc, 1, int(np.argmin(d)))
        p = h.position(self.pc, 1)
        up = cfg.fixture.post_height + cfg.lift
        x, y = float(target_xy[0]), float(target_xy[1])
        q = p[:2] + 0.6 * (np.array([x, y]) - p[:2])
        self.advance(h.move(self.pc, {1: [[q[0], q[1], up], [x, y, up], [x, y, z0]]}, cfg.speed))
        h.release(self.pc, 1)
        h.hold(self.pc, 1)
        self.advance(self.pc.get_time() + cfg.settle)
        h.park(self.pc, 1)
        return True

    def verdict(self, X: np.ndarray, upto: int):
        c = self.cfg
        return assess(X, self.layout.anchor, self.layout.slots[:upto + 1], c.seat_tolerance,
                      c.fixture.post_height, c.slack_ratio, anchor_arc=-0.5 * self.spec.link_length)


def _placement(cell: _Cell, X: np.ndarray, j: int, extra: float = 0.0, target=None) -> int:
    """The node to take into fixture j, from the estimate X: the arc of the previous route point's passage (the
    connector for j = 0) plus 1 + allowance times the span's length as carried — from the previous route point on
    the board to the node above the slot (or above ``target``, where a planted drop lays it) at the carrying height
    h, √(d² + h²), so that the wire is not pulled taut (and the previous fixture not unseated) while it is lifted —
    plus ``extra``."""
    lay, cfg = cell.layout, cell.cfg
    start = -0.5 * cell.spec.link_length if j == 0 else passage(X, lay.slots[j - 1]).arc
    h = cfg.fixture.post_height + cfg.lift
    d = lay.span_lengths()[j] if target is None else float(np.linalg.norm(np.asarray(target) - lay.route[j]))
    return node_at_arc(X, start + math.hypot(d, h) * (1.0 + cfg.allowance) + extra, at_least=True)


def _seat_point(layout: BoardLayout, j: int, bias: float) -> np.ndarray:
    """Where fixture j's wire is laid (2,): the slot centre moved ``bias`` across the slot, away from the side of its
    axis the previous route point lies on (the side the incoming wire crosses the clip from); the centre itself when
    that point lies on the axis (the last fixture's axis is its incoming direction)."""
    n = layout.normals[j]
    across = float(np.dot(layout.route[j] - layout.slots[j], n))
    return layout.slots[j] - np.sign(across) * bias * n if abs(across) > 1e-6 else layout.slots[j].copy()


def harness_trial(item) -> dict:
    """``item = (config, seed, plant, meshcat)``; ``plant`` = (kind, fixture) with kind in :data:`PLANTS`.

    Returns the layout, every check (``checks``: fixture, attempt, the estimate's and the truth's verdicts for the
    fixture and its span, and whether a failure was planted there), the final truth (``success``: every fixture
    seated and no span loose, no link above the rope's tension limit, the simulation intact), redo counts, missed
    grasps, the peak tension and the final estimate's mean node error.  A simulation that fails (a RuntimeError from
    Drake) ends the trial as failed, its first line in ``error``."""
    cfg, seed, plant, meshcat = item
    wall = time.perf_counter()
    kind, planted_at = plant
    if kind not in PLANTS:
        raise ValueError(f"plant kind must be one of {PLANTS}, got {kind!r}")
    rng = np.random.default_rng([seed, 7])
    layout = random_layout(rng, cfg.fixtures, cfg.anchor, cfg.spacing, cfg.lateral, cfg.fixture,
                           max_route=cfg.max_route_fraction * cfg.n_links * RopeSpec().link_length)
    cell = _Cell(cfg, layout, meshcat)
    if meshcat is not None:
        meshcat.StartRecording(frames_per_second=10.0)
    try:
        checks, redos = _route(cell, kind, planted_at)
        error = None
    except RuntimeError as e:  # the simulation failed (e.g. a contact solve on non-finite values): a failed trial
        checks, redos, error = getattr(e, "checks", []), getattr(e, "redos", 0), str(e).splitlines()[0][:200]
    X = cell.estimate() if error is None else np.full((cfg.n_links, 3), np.nan)
    final_est = cell.verdict(X, cfg.fixtures - 1) if error is None else None
    truth = cell.truth()
    if np.all(np.isfinite(truth)):
        final = cell.verdict(truth, cfg.fixtures - 1)
    else:  # the simulation blew up: nothing is assembled
        final = HarnessVerdict(np.zeros(cfg.fixtures, bool), np.full(cfg.fixtures, np.inf),
                               np.ones(cfg.fixtures, bool), [])
    if meshcat is not None:
        meshcat.StopRecording()
        meshcat.PublishRecording()
    return {"seed": seed, "plant": [kind, int(planted_at)], "slots": layout.slots.tolist(),
            "axes": layout.axes.tolist(),
            "checks": checks, "redos": redos, "error": error,
            "success": bool(error is None and np.all(final.ok) and cell.max_tension <= cell.spec.tension_limit),
            "final_seated": final.seated.tolist(), "final_ratio": final.ratio.tolist(),
            "final_est_ok": None if final_est is None else final_est.ok.tolist(),
            "final_error_mm": float(1e3 * np.linalg.norm(X - truth, axis=1).mean()),
            "max_tension_N": cell.max_tension, "missed_grasps": cell.misses, "observer_restarts": cell.restarts,
            "sim_time_s": float(cell.pc.get_time()),
            "final_estimate": X.tolist(), "final_truth": truth.tolist(), "wall_s": time.perf_counter() - wall}


def _route(cell: _Cell, kind: str, planted_at: int) -> tuple[list, int]:
    """The routing loop of :func:`harness_trial` (module docstring); returns (checks, redos).  A RuntimeError from the
    simulation carries the checks so far as its ``checks`` and ``redos`` attributes."""
    checks = []
    try:
        _route_loop(cell, kind, planted_at, checks)
    except RuntimeError as e:
        e.checks, e.redos = checks, sum(c["attempt"] > 1 for c in checks)
        raise
    return checks, sum(c["attempt"] > 1 for c in checks)


def _route_loop(cell: _Cell, kind: str, planted_at: int, checks: list) -> None:
    """Appends one record to ``checks`` after every placement (a redo is a placement whose attempt is > 1)."""
    cfg, layout = cell.cfg, cell.layout
    attempts = np.zeros(cfg.fixtures, int)  # placements of each fixture so far
    X = cell.estimate()
    routed = 0  # fixtures 0 … routed - 1 have been placed at least once
    while True:
        failing = []
        if routed:
            est = cell.verdict(X, routed - 1)
            failing = [k for k in range(routed) if not est.ok[k]]
        k = failing[0] if failing else None
        if k is not None and attempts[k] <= cfg.max_redos:  # redo the first failed fixture
            if est.loose[k] and est.seated[k] and np.isfinite(est.ratio[k]):  # slack: pull the excess out first,
                # the node in the slot laid further along the route (at most twice a planted slack's length)
                excess = (est.ratio[k] - 1.0 - cfg.allowance) * layout.span_lengths()[k]
                pull = min(cfg.pull_fraction * max(excess, 0.0), 2.0 * cfg.slack_length)
                cell.carry(X, est.passages[k].node, layout.slots[k] + pull * layout.axes[k])
                X = cell.estimate()
            j, planted = k, "none"
            cell.carry(X, _placement(cell, X, j), _seat_point(layout, j, cfg.seat_bias))
        elif routed < cfg.fixtures and k is None:
            j = routed
            routed += 1
            planted = kind if (kind != "none" and planted_at == j) else "none"
            target, extra = _seat_point(layout, j, cfg.seat_bias), 0.0
            if planted == "drop":
                n = layout.normals[j]
                outward = np.sign(n[1] * (layout.slots[j, 1] - layout.anchor[1])) or 1.0
                target = layout.slots[j] + outward * cfg.drop_offset * n  # beside the slot, away from the line
            if planted == "slack":
                extra = cfg.slack_length
            cell.carry(X, _placement(cell, X, j, extra, target), target)
        else:
            break  # all routed and checked, or a fixture out of redos
        attempts[j] += 1
        X = cell.estimate()
        est, tru = cell.verdict(X, routed - 1), cell.verdict(cell.truth(), routed - 1)
        checks.append({"placed": j, "attempt": int(attempts[j]), "planted": planted, "routed": routed,
                       "est_seated": est.seated.tolist(), "est_loose": est.loose.tolist(),
                       "true_seated": tru.seated.tolist(), "true_loose": tru.loose.tolist(),
                       "est_ratio": est.ratio.tolist(), "true_ratio": tru.ratio.tolist(),
                       "est_distance_mm": [1e3 * p.distance for p in est.passages],
                       "true_distance_mm": [1e3 * p.distance for p in tru.passages]})
