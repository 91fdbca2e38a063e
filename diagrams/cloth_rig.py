"""The cloth tracking rig (Fig. 6.10): a T-shirt on a table folded in eight steps by a person's two hands, seen by a
depth camera above.

Why not a MultibodyPlant: the issue allows Drake's deformable FEM body or a mass-spring sheet; Drake's FEM sheet was
not tried or timed here.  The sheet is the mass-spring cloth of :mod:`leafsystems.deformable.sheet` (the
dissertation's cloth model, and the observer's virtual sheet), and the camera a z-buffer renderer of the same pinhole
model as the rope's camera (:class:`leafsystems.deformable.perception.CameraConfig`; ``segment_depth`` back-projects
its pixels as ``DepthImageToPointCloud`` does), so that the sheet's changing mesh is what the camera sees.

**The hands** (:class:`FoldStep`, :class:`FoldScript`): at the start of a step each hand pinches the sheet where a
material point of the shirt now is, taking the nodes within ``grasp_radius`` of it in x-y (the whole stack, or the
top layer to unfold it), carries those nodes rigidly along an arc to its target — lerp(p0, p1, s) lifted by
``lift`` · |p1 − p0| · sin(π s), with s a minimum-jerk time law over ``duration`` — and lets go; ``rest`` s follow.
A fold's target is the pinch point mirrored across the fold line; a carry's the pinch points turned and shifted.
Each hand is drawn for the camera as a 4 cm sphere above the pinch and a forearm of spheres reaching to the person,
who stands at −y: the hands hide the cloth under them.

**The camera** (:func:`render_depth`): every triangle of the sheet is rasterised (perspective-correct depth, 1/z
interpolated, at the pixels whose centre lies inside the projected triangle; pixel (u, v) is centred on the
projection (u, v), as ``segment_depth`` and ``DepthImageToPointCloud`` back-project it) and every hand sphere
ray-cast; the nearest surface wins each pixel, labelled :data:`CLOTH_LABEL` or :data:`HAND_LABEL` (the colour filter
of Sec. 6.4 that separates the red shirt from the rest).
"""


import math
from dataclasses import dataclass, field

import numpy as np

from leafsystems.deformable.perception import CameraConfig, segment_depth
from leafsystems.deformable.sheet import SheetParams, neighbour_pairs, sheet_step
from models.cloth import ClothMesh, TShirtSpec, tshirt_mesh

__all__ = [
    "CLOTH_LABEL",
    "HAND_LABEL",
    "ClothRun",
    "FoldScript",
    "FoldStep",
    "default_fold_steps",
    "hand_spheres",
    "render_depth",
    "simulate_folding",
]

CLOTH_LABEL = 1
HAND_LABEL = 2


@dataclass
class FoldStep:
    """One step of the folding, planned from the sheet's state at the step's start, as a person looks before acting.

    ``grasp`` (H, 2): material points of the flat shirt (its own frame, m), one per hand; a hand pinches the node
    nearest to its material point where that node is now, and takes every node within the script's grasp radius of
    it in x-y (``layer`` "all": the whole stack there) or only those no more than 1 cm below it (``layer`` "top": the
    top layer, to unfold it).  ``kind`` "fold": each hand's target is its pinch point mirrored across the fold line,
    the line through the current positions of the two material points ``line`` (2, 2); "carry": the pinch points
    turned by ``turn_deg`` (counter-clockwise) about their centroid and shifted by ``shift`` (2,) (m).  ``lift``: the
    arc's height per metre of travel."""

    name: str = ""
    grasp: list[list[float]] = field(default_factory=list)
    kind: str = "fold"
    line: list[list[float]] = field(default_factory=list)
    shift: list[float] = field(default_factory=lambda: [0.0, 0.0])
    turn_deg: float = 0.0
    layer: str = "all"
    lift: float = 0.5

    def validate(self) -> None:
        if self.kind not in ("fold", "carry"):
            raise ValueError(f"FoldStep {self.name!r}: kind must be 'fold' or 'carry', got {self.kind!r}")
        if self.layer not in ("all", "top"):
            raise ValueError(f"FoldStep {self.name!r}: layer must be 'all' or 'top', got {self.layer!r}")
        if np.asarray(self.grasp, float).size == 0 or np.asarray(self.grasp, float).shape[-1] != 2:
            raise ValueError(f"FoldStep {self.name!r}: grasp needs at least one material point [x, y]")
        if self.kind == "fold" and np.asarray(self.line, float).shape != (2, 2):
            raise ValueError(f"FoldStep {self.name!r}: a fold needs line = two material points [[x, y], [x, y]]")

    def targets(self, pinch: np.ndarray, line_points: np.ndarray | None) -> np.ndarray:
        """The hands' targets (H, 2) for pinch points (H, 2) and the fold line's current points (2, 2)."""
        if self.kind == "carry":
            c = pinch.mean(axis=0)
            a = math.radians(self.turn_deg)
            R = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
            return (pinch - c) @ R.T + c + np.asarray(self.shift, float)
        o, d = line_points[0], line_points[1] - line_points[0]
        d = d / np.linalg.norm(d)
        r = pinch - o
        return o + 2.0 * (r @ d)[:, None] * d - r


def default_fold_steps(spec: TShirtSpec | None = None) -> list[FoldStep]:
    """Eight steps for the T-shirt (flat, body centred at the origin, collar at +y): the two sleeves onto the body, the
    two sides onto the middle third, the bottom half up; then the bottom half, the right side and the left side unfolded
    again (their top layer pinched), the sleeves left folded."""
    spec = spec or TShirtSpec()
    w, L = spec.body_width / 2, spec.body_length / 2
    s, sw = spec.sleeve_length, spec.sleeve_width
    t = spec.body_width / 6
    return [
        FoldStep("left sleeve in", [[-w - s, L], [-w - s, L - sw]], line=[[-w, -L], [-w, L]]),
        FoldStep("right sleeve in", [[w + s, L], [w + s, L - sw]], line=[[w, -L], [w, L]]),
        FoldStep("left side in", [[-w, -L], [-w, L]], line=[[-t, -L], [-t, L]]),
        FoldStep("right side in", [[w, -L], [w, L]], line=[[t, -L], [t, L]]),
        FoldStep("bottom half up", [[-t, -L], [t, -L]], line=[[-t, 0.0], [t, 0.0]]),
        FoldStep("unfold the bottom half", [[-t, -L], [t, -L]], line=[[-t, 0.0], [t, 0.0]], layer="top"),
        FoldStep("unfold the right side", [[w, -L], [w, L]], line=[[t, -L], [t, L]], layer="top"),
        FoldStep("unfold the left side", [[-w, -L], [-w, L]], line=[[-t, -L], [-t, L]], layer="top"),
    ]


@dataclass
class FoldScript:
    """The hands' timing (s) and reach: ``settle`` before the first step, per step ``duration`` of the move and
    ``rest`` after the release; ``grasp_radius`` (m) of a pinch in x-y; ``hand_radius`` (m) of the drawn hand."""

    steps: list[FoldStep] = field(default_factory=default_fold_steps)
    settle: float = 0.5
    duration: float = 3.0
    rest: float = 0.7
    grasp_radius: float = 0.035
    hand_radius: float = 0.04

    def total_time(self) -> float:
        return self.settle + len(self.steps) * (self.duration + self.rest)


def _min_jerk(s):
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


def hand_spheres(hands: np.ndarray, hand_radius: float, person=(0.0, -0.7, 0.45)) -> np.ndarray:
    """Spheres (S, 4) [x, y, z, r] (m) drawing each hand (H, 3): a sphere of ``hand_radius`` centred ``hand_radius``
    above the pinch point, and a forearm of spheres of radius 0.8 ``hand_radius`` every ``hand_radius`` toward the
    person's shoulder (``person``, the same y and z for both hands, x halfway to the hand's)."""
    out = []
    for p in np.asarray(hands, float).reshape(-1, 3):
        c = p + [0.0, 0.0, hand_radius]
        out.append([*c, hand_radius])
        shoulder = np.array([0.5 * c[0] + 0.5 * person[0], person[1], person[2]])
        n = max(2, int(np.linalg.norm(shoulder - c) / hand_radius))
        for t in np.linspace(0.0, 1.0, n)[1:]:
            out.append([*(c + t * (shoulder - c)), 0.8 * hand_radius])
    return np.asarray(out, float).reshape(-1, 4)


def render_depth(camera: CameraConfig, X: np.ndarray, triangles: np.ndarray, spheres: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Depth (H, W) float32 (m, inf where nothing) and label (H, W) int16 (0 background, :data:`CLOTH_LABEL`,
    :data:`HAND_LABEL`) of the mesh (X (N, 3) world, ``triangles`` (T, 3)) and the spheres (S, 4) seen by ``camera``
    (module docstring)."""
    info, X_WC = camera.info(), camera.X_WC()
    W, H = info.width(), info.height()
    fx, fy, cx, cy = info.focal_x(), info.focal_y(), info.center_x(), info.center_y()
    R_CW = X_WC.rotation().matrix().T
    p_C = (np.asarray(X, float) - X_WC.translation()) @ R_CW.T
    depth = np.full(H * W, np.inf)
    label = np.zeros(H * W, np.int16)
    tri = np.asarray(triangles, int)
    z = p_C[:, 2]
    ok_t = np.all(z[tri] > camera.near, axis=1)
    tri = tri[ok_t]
    if len(tri):
        u = fx * p_C[:, 0] / z + cx
        v = fy * p_C[:, 1] / z + cy
        U, V, Z = u[tri], v[tri], z[tri]  # (T, 3)
        u0 = np.clip(np.ceil(U.min(1)), 0, W - 1).astype(int)
        u1 = np.clip(np.floor(U.max(1)), 0, W - 1).astype(int)
        v0 = np.clip(np.ceil(V.min(1)), 0, H - 1).astype(int)
        v1 = np.clip(np.floor(V.max(1)), 0, H - 1).astype(int)
        B = int(max((u1 - u0).max(), (v1 - v0).max())) + 1
        ou, ov = np.meshgrid(np.arange(B), np.arange(B))
        pu = u0[:, None] + ou.ravel()[None]  # (T, B²) candidate pixel columns
        pv = v0[:, None] + ov.ravel()[None]
        inside_box = (pu <= u1[:, None]) & (pv <= v1[:, None])
        # barycentric coordinates of the pixel (u, v), centred on (u, v) of the projection (CameraInfo's convention)
        (ax, bx, cx_), (ay, by, cy_) = U.T[:, :, None], V.T[:, :, None]
        den = (by - cy_) * (ax - cx_) + (cx_ - bx) * (ay - cy_)
        den = np.where(np.abs(den) < 1e-12, np.nan, den)
        l0 = ((by - cy_) * (pu - cx_) + (cx_ - bx) * (pv - cy_)) / den
        l1 = ((cy_ - ay) * (pu - cx_) + (ax - cx_) * (pv - cy_)) / den
        l2 = 1.0 - l0 - l1
        inside = inside_box & (l0 >= 0) & (l1 >= 0) & (l2 >= 0)
        inv_z = l0 / Z[:, 0, None] + l1 / Z[:, 1, None] + l2 / Z[:, 2, None]
        idx = (pv * W + pu)[inside]
        d = 1.0 / inv_z[inside]
        np.minimum.at(depth, idx, d)
        label[idx[depth[idx] == d]] = CLOTH_LABEL
    if spheres is not None and len(spheres):
        for c_W, r in zip(spheres[:, :3], spheres[:, 3]):
            c = R_CW @ (c_W - X_WC.translation())
            if c[2] <= r:
                continue
            rp = r / (c[2] - r)  # the sphere's angular half-size, bounding in the normalised image plane
            cu, cv = c[0] / c[2], c[1] / c[2]
            ua = int(max(0, math.floor(fx * (cu - 2 * rp) + cx)))
            ub = int(min(W - 1, math.ceil(fx * (cu + 2 * rp) + cx)))
            va = int(max(0, math.floor(fy * (cv - 2 * rp) + cy)))
            vb = int(min(H - 1, math.ceil(fy * (cv + 2 * rp) + cy)))
            if ua > ub or va > vb:
                continue
            gu, gv = np.meshgrid(np.arange(ua, ub + 1), np.arange(va, vb + 1))
            dirs = np.stack([(gu - cx) / fx, (gv - cy) / fy, np.ones(gu.shape)], -1)
            dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
            b = dirs @ c
            disc = b * b - (c @ c - r * r)
            hit = disc >= 0
            t = b[hit] - np.sqrt(disc[hit])
            dz = t * dirs[hit][:, 2]
            idx = (gv[hit] * W + gu[hit]).ravel()
            closer = dz < depth[idx]
            depth[idx[closer]] = dz[closer]
            label[idx[closer]] = HAND_LABEL
    return depth.reshape(H, W).astype(np.float32), label.reshape(H, W)


@dataclass
class ClothRun:
    """One folding run at the camera's frame rate: ``truth`` (F, N, 3) node positions, ``raw`` the frames' cloth points
    (K_f, 3) (world, m); ``hands_start`` and ``hands`` (F, 2, 3) the hands' pinch points at the start and the end of
    each frame (NaN where a hand holds nothing), ``layer`` (F,) the pinch's layer rule ("all", "top"; "" when not
    holding), ``grasp_radius`` and ``hand_radius`` (m, the script's); ``step`` (F,) the step index under way (−1 while
    settling), ``step_names``, ``period`` (s), ``mesh``, ``max_strain`` (the largest relative stretch of a stretch
    edge over the run)."""

    truth: np.ndarray
    raw: list
    hands: np.ndarray
    hands_start: np.ndarray
    layer: list
    step: np.ndarray
    step_names: list
    period: float
    mesh: ClothMesh
    max_strain: float
    grasp_radius: float
    hand_radius: float


def simulate_folding(script: FoldScript | None = None, spec: TShirtSpec | None = None,
                     sheet: SheetParams | None = None, camera: CameraConfig | None = None, period: float = 0.1,
                     duration: float | None = None, progress=None) -> ClothRun:
    """Runs the folding (the sheet starts flat on the table, z = ``sheet.table_height`` + thickness / 2) and renders
    every frame; stops at ``duration`` (s) if given (``--quick``).  ``progress(k, n)`` is called per frame.  Defaults:
    ``FoldScript()``, ``TShirtSpec()``, ``SheetParams()``, the camera 1.2 m above (0.05, 0)."""
    script, spec, sheet = script or FoldScript(), spec or TShirtSpec(), sheet or SheetParams()
    camera = camera or CameraConfig(position=[0.05, 0.0, 1.2])
    mesh = tshirt_mesh(spec)
    x = mesh.X0 + [0.0, 0.0, sheet.table_height + 0.5 * sheet.thickness]
    v = np.zeros_like(x)
    exclude = neighbour_pairs(mesh)
    end = script.total_time() if duration is None else min(duration, script.total_time())
    n_frames = int(round(end / period))
    per_step = script.duration + script.rest
    truth, raw, hands, hands_start, layers, steps = [], [], [], [], [], []
    strain = 0.0
    grasp = None  # (step index, node indices per hand, their offsets, p0 (H, 3), p1 (H, 3), lift)
    for k in range(n_frames):
        t0 = k * period
        i = int((t0 - script.settle) // per_step) if t0 >= script.settle else -1
        if i >= len(script.steps):
            i = -1
        local = t0 - script.settle - i * per_step if i >= 0 else -1.0
        moving = i >= 0 and local < script.duration - 1e-9
        pinned = None
        if moving:
            if grasp is None or grasp[0] != i:
                step = script.steps[i]
                step.validate()
                nodes, offsets, p0 = [], [], []
                for g in np.asarray(step.grasp, float).reshape(-1, 2):
                    node = _material_node(mesh, g)
                    near = np.linalg.norm(x[:, :2] - x[node, :2], axis=1) <= script.grasp_radius
                    if step.layer == "top":
                        near &= x[:, 2] >= x[node, 2] - 0.01
                    sel = np.union1d(np.nonzero(near)[0], [node])
                    c = x[node].copy()
                    nodes.append(sel)
                    offsets.append(x[sel] - c)
                    p0.append(c)
                taken = set()
                for h, sel in enumerate(nodes):  # a node pinched by two hands goes with the first
                    keep = np.array([j not in taken for j in sel.tolist()], bool)
                    taken |= set(sel.tolist())
                    nodes[h], offsets[h] = sel[keep], offsets[h][keep]
                p0 = np.asarray(p0)
                line = None
                if step.kind == "fold":
                    line = np.array([x[_material_node(mesh, m), :2] for m in np.asarray(step.line, float)])
                p1 = np.c_[step.targets(p0[:, :2], line), p0[:, 2]]
                grasp = (i, nodes, offsets, p0, p1, step.lift)
            _, nodes, offsets, p0, p1, lift = grasp
            pinned = np.concatenate(nodes)

            def hand_at(tau, local=local, p0=p0, p1=p1, lift=lift):
                """The hands' pinch points (H, 3) at ``tau`` s into this frame."""
                sv = float(_min_jerk((local + tau) / script.duration))
                rise = lift * np.linalg.norm(p1[:, :2] - p0[:, :2], axis=1) * math.sin(math.pi * sv)
                return p0 + sv * (p1 - p0) + np.c_[np.zeros((len(p0), 2)), rise]

            def positions(tau, offsets=offsets, hand_at=hand_at):
                return np.concatenate([c + off for c, off in zip(hand_at(tau), offsets)])

            x, v = sheet_step(x, v, mesh, sheet, period, pinned=pinned, pinned_positions=positions, exclude=exclude)
            hand_start, hand_now = hand_at(0.0), hand_at(period)
            layer = script.steps[i].layer
        else:
            x, v = sheet_step(x, v, mesh, sheet, period, exclude=exclude)
            hand_start = hand_now = np.full((2, 3), np.nan)
            layer = ""
        strain = max(strain, float(np.max(np.linalg.norm(x[mesh.stretch[:, 0]] - x[mesh.stretch[:, 1]], axis=1)
                                          / mesh.stretch_rest - 1.0)))
        visible = hand_now[np.all(np.isfinite(hand_now), axis=1)]
        spheres = hand_spheres(visible, script.hand_radius) if len(visible) else None
        depth, label = render_depth(camera, x, mesh.triangles, spheres)
        raw.append(segment_depth(depth, label, [CLOTH_LABEL], camera.info(), camera.X_WC()))
        truth.append(x.copy())
        hands.append(_two(hand_now))
        hands_start.append(_two(hand_start))
        layers.append(layer)
        steps.append(i)
        if progress is not None:
            progress(k + 1, n_frames)
    return ClothRun(truth=np.asarray(truth), raw=raw, hands=np.asarray(hands), hands_start=np.asarray(hands_start),
                    layer=layers, step=np.asarray(steps), step_names=[s.name for s in script.steps], period=period,
                    mesh=mesh, max_strain=strain, grasp_radius=script.grasp_radius,
                    hand_radius=script.hand_radius)


def _material_node(mesh: ClothMesh, point) -> int:
    """The node of the flat shirt nearest to the material point (2,) (its own frame, m)."""
    return int(np.argmin(np.linalg.norm(mesh.X0[:, :2] - np.asarray(point, float), axis=1)))


def _two(P: np.ndarray) -> np.ndarray:
    """P (H, 3), H ≤ 2, padded with NaN rows to (2, 3)."""
    return np.pad(P, ((0, max(0, 2 - len(P))), (0, 0)), constant_values=np.nan)[:2]
