"""Which poses to measure: an optimal experiment on the effects, free of collisions.

Measuring a pose costs minutes at the robot, so the poses are chosen for what they teach the
calibration (``python -m manipcal plan``):

1. **Candidates.** ``K`` joint configurations drawn uniformly inside the limits less a margin
   (joints given by ``fixed`` held), kept when the robot's collision geometry is free of
   self-collision (Pinocchio's ``computeCollisions`` on the URDF's ``<collision>`` shapes; the
   SRDF's disabled pairs removed when the robot has one, else the adjacent links and the pairs
   touching at the home pose, as MoveIt's setup assistant does) and the tip stays above the
   floor plane.
2. **Model.** The effects to identify (by default geometry, i.e. joint offsets + the error-frame
   components identifiable on the candidates, and the compliance of every joint that carries
   gravity), with registration and tool unknown, linearised at the nominal robot. Parameters
   the candidates cannot determine at all (pivoted QR, :func:`manipcal.core.identify.identifiability`)
   are left out: the calibration eliminates them too.
3. **Criterion.** Bayesian: each parameter has its physical prior (:func:`manipcal.arm.fitting.
   prior_sigma`, the MAP priors of the fit), registration and tool a vague one (1 m, 1 rad), the
   measurement noise ``sigma`` per axis. The information of a design is
   ``M = D^-1 D^-1 + sum_i J_i^T J_i / sigma^2`` (D the prior sigmas) and the posterior
   covariance ``M^-1``. The base criterion (``I``) is **I-optimality**: the predicted mean squared
   error of the calibrated model over the candidate poses (the workspace it will be used in),
   ``tr(W M^-1)`` with ``W`` the mean of ``J^T J`` over the candidates (Atkinson, Donev & Tobias,
   "Optimum Experimental Designs, with SAS", 2007, ch. 10.6, the "V-optimum" / integrated
   variance criterion). It weighs every parameter by what it does to predictions, so a direction
   the prior already pins down or that barely moves the point does not dominate, as it can in
   D-optimality (``log det M``, FIGAROH's and the calibration literature's usual choice, also
   available). The default, ``L``, is the same error averaged over the designs with each pose
   left out in turn (Woodbury downdates): the calibration chooses its effects by leave-one-out
   CV below 60 poses, and a design in which some pose alone determines a direction makes that
   CV see errors the final fit would not make, so it drops effects the fit needs (simulated
   iiwa, 20 poses, 10 seeds: I 1.19-1.57x the noise floor, L 1.20-1.34x; chosen on those
   simulations, benchmarks/README.md). Checked again once the planning model kept its
   stiffness columns (:func:`planning_model`), on 20 seeds (0-9, 20-29): I 1.12-1.68x, mean
   1.26x, 16 within 1.3x; L 1.21-1.39x, mean 1.28x, 13 within 1.3x. L stays: its worst seed is
   the better one (I's 1.57x and 1.68x are transmissions and backlashes the robot does not have,
   named on the leave-one-out CV of 20 poses).
4. **Search.** Greedy (each step the candidate that lowers the criterion most, by the rank-3
   update of ``M^-1``), then Fedorov exchange passes (each chosen pose swapped for the best
   candidate while that improves the criterion); for ``L`` then exchange passes on the
   leave-one-out error among the :data:`LOO_SHORTLIST` best candidates of each swap.
5. **Order.** Nearest neighbour from the last measured pose (or the pose nearest the middle of
   the joint ranges), then 2-opt, on the joint-space distance: a short path between poses.

``q_from`` (``--from measured.csv``) poses enter ``M`` first: the plan is what to measure next.
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from threadpoolctl import threadpool_limits

from ..core import progress
from .model import ArmModel
from ..effects.effect import PoseSet
from ..errors import CalibrationError
from .robot import Robot, continuous_as_revolute, example_robot_data_dir

log = logging.getLogger(__name__)

#: Vague prior of the registration and tool parameters [m or rad]: unknown before the fit.
VAGUE_PRIOR = 1.0
#: Tracker noise per axis assumed by the criterion [m] (a laser tracker at a few metres).
DEFAULT_NOISE_M = 1e-5
#: Margin kept from a prismatic joint's limits [m] (``margin_deg`` is for revolute joints).
PRISMATIC_MARGIN_M = 0.01
#: Random designs of the same size the plan is compared with (their mean figures are quoted).
N_RANDOM_DESIGNS = 20
#: example-robot-data robots whose SRDF lists the link pairs that never collide.
_ERD_SRDF = {"panda": "panda_description/srdf/panda.srdf", "ur5": "ur_description/srdf/ur5.srdf",
             "kinova": "kinova_description/srdf/kinova.srdf", "xarm7": "xarm_description/srdf/xarm7.srdf",
             "z1": "z1_description/srdf/z1.srdf"}


# -- constraints ----------------------------------------------------------------------------

def default_srdf(robot: Robot) -> Path | None:
    """The SRDF of a known robot, or ``<urdf stem>.srdf`` beside (or in ``../srdf/`` of) the URDF."""
    rel = _ERD_SRDF.get(robot.source_name)
    if rel is not None:
        return example_robot_data_dir() / rel
    p = Path(robot.urdf_path)
    for cand in (p.with_suffix(".srdf"), p.parent.parent / "srdf" / (p.stem + ".srdf")):
        if cand.is_file():
            return cand
    return None


class CollisionChecker:
    """Self-collision of a robot's chain on the URDF's collision geometry (Pinocchio + coal).

    Parameters
    ----------
    robot : Robot
    srdf : str or Path, optional
        Disabled collision pairs. Default :func:`default_srdf`; without one, the pairs of
        adjacent links (same or parent joint) and those in contact at the home pose (the middle
        of the joint ranges, clipped to zero where zero is inside) are disabled, as MoveIt's
        setup assistant disables "adjacent" and "default" pairs.

    Attributes
    ----------
    n_pairs : int
        Collision pairs checked.
    srdf : Path or None
    disabled_at_home : list of str
        Pairs disabled because they touch at the home pose (no SRDF only).
    """

    def __init__(self, robot: Robot, srdf=None):
        self.robot = robot
        path = Path(robot.urdf_path)
        text = path.read_text()
        xml = continuous_as_revolute(text) or text
        package_dirs = [str(path.parent)]
        try:
            package_dirs.append(str(example_robot_data_dir().parent.parent))
        except CalibrationError:
            pass
        full = pin.buildModelFromXML(xml)
        try:
            geom = pin.buildGeomFromUrdfString(full, xml, pin.COLLISION, package_dirs=package_dirs)
        except Exception as exc:  # missing mesh files and parser errors alike
            raise CalibrationError(f"{path}: cannot read the collision geometry ({exc})") from exc
        if geom.ngeoms == 0:
            raise CalibrationError(f"{path}: the URDF has no <collision> geometry; plan cannot check "
                                   "self-collision (add collision shapes, or a URDF that has them)")
        keep = set(robot.joint_names)
        locked = [j for j in range(1, full.njoints) if full.names[j] not in keep]
        if locked:
            model, geoms = pin.buildReducedModel(full, [geom], locked, pin.neutral(full))
            geom = geoms[0]
        else:
            model = full
        if tuple(model.names[1:]) != tuple(robot.joint_names):
            raise CalibrationError(f"{path}: the collision model's joints {list(model.names[1:])} are not "
                                   f"the chain's {list(robot.joint_names)}")
        geom.addAllCollisionPairs()
        self.srdf = Path(srdf) if srdf is not None else default_srdf(robot)
        self.disabled_at_home: list[str] = []
        if self.srdf is not None:
            pin.removeCollisionPairs(model, geom, str(self.srdf), False)
        else:
            self._remove_adjacent(model, geom)
        self.model, self.geom = model, geom
        self.data, self.gdata = model.createData(), pin.GeometryData(geom)
        if self.srdf is None:
            self._remove_touching_at_home()
        self.n_pairs = len(geom.collisionPairs)

    @staticmethod
    def _remove_adjacent(model, geom) -> None:
        pairs = []
        for cp in geom.collisionPairs:
            a = geom.geometryObjects[cp.first].parentJoint
            b = geom.geometryObjects[cp.second].parentJoint
            if a == b or model.parents[a] == b or model.parents[b] == a:
                pairs.append((cp.first, cp.second))
        for i, j in pairs:  # by index: the pair objects view a vector that shrinks as pairs go
            geom.removeCollisionPair(pin.CollisionPair(i, j))

    def home(self) -> np.ndarray:
        """Home pose: the middle of the joint ranges, zero where zero is inside them [rad or m]."""
        lo, hi = self.robot.lower, self.robot.upper
        return np.where((lo <= 0) & (hi >= 0), 0.0, (lo + hi) / 2)

    def _remove_touching_at_home(self) -> None:
        pin.computeCollisions(self.model, self.data, self.geom, self.gdata, self.home(), False)
        touching = [(cp.first, cp.second) for cp, res in zip(self.geom.collisionPairs, self.gdata.collisionResults)
                    if res.isCollision()]
        for i, j in touching:
            self.disabled_at_home.append("-".join(self.geom.geometryObjects[k].name for k in (i, j)))
            self.geom.removeCollisionPair(pin.CollisionPair(i, j))
        if touching:
            self.gdata = pin.GeometryData(self.geom)

    def colliding(self, q) -> np.ndarray:
        """Whether each configuration is in self-collision.

        Parameters
        ----------
        q : ndarray, shape (N, n) [rad or m]

        Returns
        -------
        ndarray of bool, shape (N,)
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        m, d, g, gd = self.model, self.data, self.geom, self.gdata
        return np.array([pin.computeCollisions(m, d, g, gd, qk, True) for qk in q], dtype=bool)

    def first_collision(self, q) -> str | None:
        """``"link_a-link_b"`` of the first colliding pair at one configuration, or None."""
        if not pin.computeCollisions(self.model, self.data, self.geom, self.gdata, np.asarray(q, float), True):
            return None
        for cp, res in zip(self.geom.collisionPairs, self.gdata.collisionResults):
            if res.isCollision():
                return "-".join(self.geom.geometryObjects[i].name for i in (cp.first, cp.second))
        return None


def tip_heights(robot: Robot, q) -> np.ndarray:
    """Height of the tip frame's origin above the root frame's z = 0 plane [m], shape (N,)."""
    return robot.tip_positions(q)[:, 2]


def joint_bounds(robot: Robot, margin_deg: float, fixed: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The limits less the margin (``margin_deg`` on revolute joints, :data:`PRISMATIC_MARGIN_M`
    on prismatic ones); a fixed joint's bounds are its value. Shapes (n,), (n,)."""
    prism = np.array([t == "prismatic" for t in robot.joint_types()])
    margin = np.where(prism, PRISMATIC_MARGIN_M, np.radians(margin_deg))
    lo, hi = robot.lower + margin, robot.upper - margin
    bad = np.flatnonzero(lo > hi)
    if bad.size:
        raise CalibrationError(f"--margin-deg {margin_deg}: joint(s) {', '.join(str(j + 1) for j in bad)} have a "
                               "range narrower than twice the margin")
    for j, v in (fixed or {}).items():
        if not 1 <= j <= robot.n_joints:
            raise CalibrationError(f"--fix {j}={v}: the joint must be 1..{robot.n_joints}")
        if not robot.lower[j - 1] <= v <= robot.upper[j - 1]:
            raise CalibrationError(f"--fix {j}={v}: outside joint {j}'s limits "
                                   f"{robot.lower[j - 1]:.4g}..{robot.upper[j - 1]:.4g}")
        lo[j - 1] = hi[j - 1] = v
    return lo, hi


def feasible(robot: Robot, q, checker: CollisionChecker, floor_z: float = 0.0) -> np.ndarray:
    """Which configurations are free of self-collision with the tip above ``floor_z`` [m]. (N,) bool."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    ok = tip_heights(robot, q) > floor_z
    idx = np.flatnonzero(ok)
    ok[idx] = ~checker.colliding(q[idx])
    return ok


def candidate_poses(robot: Robot, k: int, rng, margin_deg: float = 5.0, fixed: dict | None = None,
                    checker: CollisionChecker | None = None, floor_z: float = 0.0, max_draws: int = 50):
    """``k`` feasible configurations drawn uniformly inside the limits less the margin.

    Returns
    -------
    q : ndarray, shape (k, n) [rad or m]
    stats : dict
        ``drawn``, ``rejected_collision``, ``rejected_floor``.
    """
    lo, hi = joint_bounds(robot, margin_deg, fixed)
    checker = checker or CollisionChecker(robot)
    out, drawn, r_coll, r_floor = [], 0, 0, 0
    for _ in range(max_draws):
        q = rng.uniform(lo, hi, size=(max(2 * k, 64), robot.n_joints))
        drawn += len(q)
        above = tip_heights(robot, q) > floor_z
        r_floor += int((~above).sum())
        q = q[above]
        free = ~checker.colliding(q)
        r_coll += int((~free).sum())
        out.append(q[free])
        if sum(len(a) for a in out) >= k:
            break
    q = np.concatenate(out)[:k]
    if len(q) < k:
        raise CalibrationError(f"only {len(q)} of {drawn} random configurations are free of collision and "
                               f"above the floor; need {k} candidates (check the collision geometry or the SRDF)")
    return q, {"drawn": drawn, "rejected_collision": r_coll, "rejected_floor": r_floor}


# -- the linearised model -------------------------------------------------------------------

def planning_model(robot: Robot, poses: PoseSet, effects: str | None = None) -> ArmModel:
    """The model whose parameters the plan determines, prepared on the candidate ``poses``.

    Parameters
    ----------
    effects : str, optional
        As ``calibrate --effects`` (``geometry,compliance@2``); default: geometry plus the
        compliance of every joint that carries gravity on the candidates
        (:func:`manipcal.arm.coverage.gravity_joints`), stiffness and mass part (``compliance@j`` then
        ``compliance@j+mass``: the true masses differ from the URDF's, and the diagnosis fits
        that part under its prior). ``compliance@j+all`` is planned for as those two effects:
        its stiffness column is a combination of the mass columns, and in one identifiability
        group the pivoted QR kept the mass columns and eliminated the stiffness, so the whole
        sag had to be carried by the mass columns' small priors (a 0.4-0.8 mrad sag at 1.4-2.6
        prior sigmas per column): the design then planned for the wrong uncertainty, and a MAP
        fit of that model on 20 random poses of the simulated iiwa of benchmarks/plan_u95.py was
        2.5-4.0x the noise floor against the 1.6-1.7x its posterior predicted (seeds 0-3; with
        the stiffness first, 1.6-2.0x against 1.6-1.7x). Every stiffness comes before every
        mass part, the order in which the diagnosis adds them.
    """
    from .coverage import gravity_joints
    from ..diagnosis.search import geometry_effects
    from ..pipeline.run import parse_effects, per_joint_effects

    if effects is None:
        labels = ["geometry"] + [f"compliance@{j}+all" for j in gravity_joints(robot, poses.q)]
    else:
        labels = parse_effects(effects, robot.n_joints, robot.joint_types())
    # compliance@j+all as the stiffness, then (after every stiffness) the mass part
    split = [lab[: -len("+all")] if lab.endswith("+all") else lab for lab in labels]
    labels = split + [lab.replace("+all", "+mass") for lab in labels if lab.endswith("+all")]
    if "learned" in labels:
        raise CalibrationError("--effects: plan has no linear model of 'learned'; leave it out")
    nominal = ArmModel(robot, ("0",), ())
    out = []
    if "geometry" in labels:
        out += geometry_effects(nominal, poses, np.zeros(len(nominal.space())))
    out += per_joint_effects(robot, poses, labels, out)
    return nominal.with_effects(out)


@dataclass
class Design:
    """The linear-Gaussian experiment of a planning model (see the module docstring).

    Attributes
    ----------
    names : list of str
        The parameters planned for (the identifiable ones).
    prior : ndarray, shape (P,)
        Prior sigma of each [its unit]; :data:`VAGUE_PRIOR` for registration and tool.
    rows : ndarray, shape (K, 3, P)
        Each candidate's Jacobian times the prior sigmas over the noise (whitened, unitless).
    W : ndarray, shape (P, P)
        Mean over the candidates of (J D)^T (J D) [m^2]: predicted mean squared error = tr(W Sigma).
    sigma : float [m]
        Measurement noise per axis.
    units : list of str
        Unit of each parameter (``m``, ``rad``, ``rad/(N m)``...).
    """

    names: list
    prior: np.ndarray
    rows: np.ndarray
    W: np.ndarray
    sigma: float
    units: list = field(default_factory=list)
    #: ``D`` (P, P) when the prior is not diagonal (a fleet's): the whitened parameters are
    #: ``D^-1 x``, ``D D^T`` the prior covariance; ``prior`` then holds its standard deviations.
    root: np.ndarray | None = None

    def information(self, rows: np.ndarray) -> np.ndarray:
        """I + sum of the whitened rows' Gram matrices, shape (P, P)."""
        R = rows.reshape(-1, rows.shape[-1])
        return np.eye(len(self.names)) + R.T @ R

    def posterior(self, M: np.ndarray) -> np.ndarray:
        """Whitened posterior covariance M^-1 (Cholesky), shape (P, P)."""
        import scipy.linalg

        c = scipy.linalg.cho_factor(M)
        return scipy.linalg.cho_solve(c, np.eye(len(M)))

    def mse(self, M: np.ndarray) -> float:
        """Predicted mean squared error of the calibrated model over the candidates [m^2]."""
        return float(np.sum(self.W * self.posterior(M)))

    def std(self, M: np.ndarray) -> np.ndarray:
        """Posterior standard deviation of each parameter [its unit], shape (P,)."""
        if self.root is not None:
            return np.sqrt(np.clip(np.diag(self.root @ self.posterior(M) @ self.root.T), 0.0, None))
        return np.sqrt(np.clip(np.diag(self.posterior(M)), 0.0, None)) * self.prior

    def gains(self, Sigma: np.ndarray, cand: np.ndarray, criterion: str) -> np.ndarray:
        """Decrease of the criterion if each candidate were added, shape (len(cand),).

        With B = A Sigma (A a candidate's 3 whitened rows) and S = I + B A^T, the updated
        posterior is Sigma - B^T S^-1 B: the MSE falls by tr(S^-1 B W B^T) and log det M rises
        by log det S.
        """
        K, P = len(self.rows), self.rows.shape[-1]
        # one GEMM over every candidate's rows (a batched product of 3 x P blocks is ~10x slower)
        B = (self.rows.reshape(3 * K, P) @ Sigma).reshape(K, 3, P)[cand]
        A = self.rows[cand]
        S = B @ A.transpose(0, 2, 1) + np.eye(3)
        if criterion == "D":
            return np.linalg.slogdet(S)[1]
        BW = (B.reshape(-1, P) @ self.W).reshape(B.shape)
        T = BW @ B.transpose(0, 2, 1)
        return np.trace(np.linalg.solve(S, T), axis1=1, axis2=2)

    def loo_mse(self, M: np.ndarray, chosen) -> float:
        """Mean over the chosen poses of the predicted MSE with that pose left out [m^2].

        Dropping pose i (whitened rows A) turns the posterior into Sigma + B^T (I - H)^-1 B with
        B = A Sigma and H = B A^T (Woodbury), so its MSE grows by tr((I - H)^-1 B W B^T): the
        linearised leave-one-out error of the design.
        """
        Sigma = self.posterior(M)
        A = self.rows[np.asarray(chosen)]
        P = A.shape[-1]
        B = (A.reshape(-1, P) @ Sigma).reshape(A.shape)
        H = B @ A.transpose(0, 2, 1)
        BW = (B.reshape(-1, P) @ self.W).reshape(B.shape)
        G = BW @ B.transpose(0, 2, 1)
        grow = np.trace(np.linalg.solve(np.eye(3) - H, G), axis1=1, axis2=2)
        return float(np.sum(self.W * Sigma) + np.mean(grow))

    def value(self, M: np.ndarray, criterion: str) -> float:
        """The criterion of an information matrix: MSE [m^2] (I) or -log det M (D); lower is better."""
        return self.mse(M) if criterion in ("I", "L") else -float(np.linalg.slogdet(M)[1])


def build_design(model: ArmModel, q_cand: np.ndarray, sigma: float = DEFAULT_NOISE_M,
                 fleet=None) -> tuple[Design, np.ndarray]:
    """The :class:`Design` of ``model`` on the candidates, and the identifiable columns.

    With ``fleet`` (a :class:`manipcal.fleet.prior.FleetPrior`) the prior is the fleet's on the
    parameters it holds (its covariance's Cholesky factor whitens them), the effects' own on the
    others, :data:`VAGUE_PRIOR` on registration and tool: every parameter is planned for (the
    prior determines what the poses do not).

    Returns
    -------
    design : Design
    kept : ndarray of int
        Indices into ``model.space()`` of the parameters planned for.
    """
    from .fitting import prior_sigma
    from ..core.identify import identifiability

    poses = PoseSet(q=q_cand, station=np.zeros(len(q_cand), dtype=int))
    sp = model.space()
    _, J = model.evaluate(np.zeros(len(sp)), poses, frame="tracker")
    if fleet is not None:
        return _fleet_design(model, J, sigma, fleet)
    ident = identifiability(J.reshape(-1, len(sp)), sp, groups=model.groups())
    kept = np.sort(ident.kept)
    prior = prior_sigma(model)[kept]
    prior = np.where(np.isfinite(prior), prior, VAGUE_PRIOR)
    JD = J[:, :, kept] * prior
    W = np.einsum("kip,kiq->pq", JD, JD) / len(q_cand)
    names = [sp.names[i] for i in kept]
    units = [sp.params[i].unit for i in kept]
    return Design(names, prior, JD / sigma, W, sigma, units), kept


def _fleet_design(model: ArmModel, J: np.ndarray, sigma: float, fleet) -> tuple[Design, np.ndarray]:
    """:func:`build_design` under a fleet's prior (its docstring)."""
    from .fitting import prior_sigma

    sp = model.space()
    P = len(sp)
    s = prior_sigma(model)
    D = np.diag(np.where(np.isfinite(s), s, VAGUE_PRIOR))
    pos = {nm: i for i, nm in enumerate(sp.names)}
    have = [k for k, nm in enumerate(fleet.names) if nm in pos]
    idx = [pos[fleet.names[k]] for k in have]
    D[np.ix_(idx, idx)] = np.linalg.cholesky(fleet.covariance[np.ix_(have, have)])
    JD = J @ D
    W = np.einsum("kip,kiq->pq", JD, JD) / len(J)
    units = [p.unit for p in sp.params]
    return Design(list(sp.names), np.sqrt(np.diag(D @ D.T)), JD / sigma, W, sigma, units, root=D), np.arange(P)


# -- search ---------------------------------------------------------------------------------

def greedy_exchange(design: Design, n: int, criterion: str = "I", M0: np.ndarray | None = None,
                    passes: int = 3) -> np.ndarray:
    """Indices of ``n`` candidates minimising the criterion: greedy, then exchange passes.

    Parameters
    ----------
    M0 : ndarray, shape (P, P), optional
        Information already in hand (prior + measured poses); the prior alone by default.

    Returns
    -------
    ndarray of int, shape (n,)
    """
    K = len(design.rows)
    if n > K:
        raise CalibrationError(f"{n} poses asked for, only {K} candidates: raise --candidates")
    M = np.eye(len(design.names)) if M0 is None else M0.copy()
    chosen: list[int] = []
    free = np.ones(K, dtype=bool)

    def gram(i):
        A = design.rows[i]
        return A.T @ A

    # one step per pose chosen, then per pose reconsidered in each exchange pass (criterion L: its
    # leave-one-out passes too); the passes stop early when nothing changes
    steps = n * (1 + passes + (passes if criterion == "L" else 0))
    with progress.bar(steps, f"plan: choosing {n} of {K} candidates", unit="pose") as bar:
        for _ in range(n):
            cand = np.flatnonzero(free)
            g = design.gains(design.posterior(M), cand, criterion)
            best = int(cand[np.argmax(g)])
            chosen.append(best)
            free[best] = False
            M += gram(best)
            bar.update()
        for _ in range(passes):
            changed = False
            for k in range(n):
                i = chosen[k]
                M_minus = M - gram(i)
                free[i] = True
                cand = np.flatnonzero(free)
                g = design.gains(design.posterior(M_minus), cand, criterion)
                best = int(cand[np.argmax(g)])
                gi = g[np.searchsorted(cand, i)]
                if best != i and g.max() > gi * (1 + 1e-9) + 1e-15:
                    chosen[k] = best
                    changed = True
                free[chosen[k]] = False
                M = M_minus + gram(chosen[k])
                bar.update()
            if not changed:
                break
        if criterion == "L":
            chosen = _loo_exchange(design, chosen, M, passes, bar)
    return np.array(chosen, dtype=int)


#: The criteria of ``plan --criterion``.
CRITERIA = {"I": "I-optimal (predicted mean squared error over the candidates)",
            "L": "I-optimal with every pose left out in turn (mean predicted MSE of the leave-one-out designs)",
            "D": "D-optimal (log det of the Bayesian information matrix)"}
#: Candidates the leave-one-out exchange scores exactly per swap: the best by the plain I gain.
LOO_SHORTLIST = 30


def _loo_exchange(design: Design, chosen: list, M: np.ndarray, passes: int, bar=None) -> list:
    """Exchange passes on :meth:`Design.loo_mse` (criterion ``"L"``): each chosen pose is swapped
    for the one of the :data:`LOO_SHORTLIST` best candidates by the plain gain that lowers the
    leave-one-out MSE most, while that improves it."""
    K = len(design.rows)
    free = np.ones(K, dtype=bool)
    free[chosen] = False
    best_val = design.loo_mse(M, chosen)
    for _ in range(passes):
        changed = False
        for k in range(len(chosen)):
            i = chosen[k]
            A = design.rows[i]
            M_minus = M - A.T @ A
            cand = np.flatnonzero(free)
            g = design.gains(design.posterior(M_minus), cand, "I")
            short = cand[np.argsort(g)[::-1][:LOO_SHORTLIST]]
            for c in short:
                trial = list(chosen)
                trial[k] = int(c)
                Ac = design.rows[c]
                M_c = M_minus + Ac.T @ Ac
                v = design.loo_mse(M_c, trial)
                if v < best_val * (1 - 1e-9):
                    free[chosen[k]], free[c] = True, False
                    chosen, M, best_val, changed = trial, M_c, v, True
                    M_minus = M - Ac.T @ Ac
            if bar is not None:   # :func:`manipcal.core.progress.bar` of greedy_exchange
                bar.update()
        if not changed:
            break
    return chosen


def order_path(q: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
    """An order of the poses with a short joint-space path: nearest neighbour, then 2-opt.

    Parameters
    ----------
    q : ndarray, shape (N, n)
    start : ndarray, shape (n,), optional
        Where the robot is (the last measured pose): the path starts nearest to it; else at
        the pose nearest the mean pose.

    Returns
    -------
    ndarray of int, shape (N,)
        Indices into ``q`` in measuring order. Distances are Euclidean in joint space [rad].
    """
    N = len(q)
    if N <= 1:
        return np.arange(N)
    # node N is where the robot starts: the last measured pose, or the mean pose
    ref = q.mean(axis=0) if start is None else np.asarray(start, dtype=float)
    pts = np.vstack([q, ref])
    D = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=2)
    if start is None:  # no robot position: begin at the pose nearest the mean, at no cost
        first = int(np.argmin(D[N, :N]))
        D[N, :] = D[:, N] = 1e9
        D[N, first] = D[first, N] = 0.0
    path, left = [N], np.ones(N, dtype=bool)
    for _ in range(N):
        d = np.where(left, D[path[-1], :N], np.inf)
        path.append(int(np.argmin(d)))
        left[path[-1]] = False
    path = np.array(path)
    # 2-opt on the open path from node N: reversing path[i..j] swaps the edges (i-1, i), (j, j+1)
    # for (i-1, j), (i, j+1); the last pose has no successor
    improved = True
    while improved:
        improved = False
        for i in range(1, N):
            for j in range(i + 1, N + 1):
                a, b = path[i - 1], path[i]
                c = path[j]
                d = path[j + 1] if j < N else None
                old = D[a, b] + (D[c, d] if d is not None else 0.0)
                new = D[a, c] + (D[b, d] if d is not None else 0.0)
                if new < old - 1e-12:
                    path[i: j + 1] = path[i: j + 1][::-1].copy()
                    improved = True
    return path[1:]


def path_length(q: np.ndarray, start: np.ndarray | None = None) -> float:
    """Joint-space length of the path through the poses in order [rad] (from ``start`` if given)."""
    pts = q if start is None else np.vstack([start, q])
    return float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum())


# -- the whole plan -------------------------------------------------------------------------

@dataclass
class Plan:
    """A plan of poses and what it is predicted to give.

    Attributes
    ----------
    q : ndarray, shape (N, n) [rad or m]
        The poses, in measuring order.
    summary : dict
        JSON-ready: criterion, predicted errors and standard deviations of the plan and of random
        designs of the same size, the constraints and the candidates' statistics.
    """

    q: np.ndarray
    summary: dict


# One BLAS thread, as in the calibration: the products here are small (a few hundred columns), and
# with two threads on the 2 shared cores a 43 x 43 Cholesky solve took 46 ms instead of 0.1 ms.
@threadpool_limits.wrap(limits=1, user_api="blas")
def make_plan(robot: Robot, n: int, *, effects: str | None = None, fixed: dict | None = None,
              q_from: np.ndarray | None = None, candidates: int = 6000, seed: int = 0,
              margin_deg: float = 5.0, criterion: str = "L", noise_m: float = DEFAULT_NOISE_M,
              floor_z: float = 0.0, srdf=None, prior=None) -> Plan:
    """Plan ``n`` poses to measure (see the module docstring).

    Parameters
    ----------
    robot : Robot
    n : int
        Poses to plan.
    effects : str, optional
        As ``calibrate --effects``; default geometry + compliance of the gravity-carrying joints.
    fixed : dict[int, float], optional
        Joints (1-based) held at a value [rad or m].
    q_from : ndarray, shape (M, n), optional
        Poses already measured: their information counts, the plan adds to them.
    candidates : int
        Feasible random candidates to choose from.
    seed : int
    margin_deg : float
        Margin from revolute joints' limits [deg].
    criterion : {"L", "I", "D"}
        See the module docstring (:data:`CRITERIA`).
    noise_m : float
        Measurement noise per axis [m].
    floor_z : float
        The tip stays above this height of the root frame [m].
    srdf : str or Path, optional
        Disabled collision pairs (default :func:`default_srdf`).
    prior : FleetPrior, optional
        A fleet's prior (:mod:`manipcal.fleet`): the plan is for the fleet's model and what the
        fleet leaves uncertain (its covariance), not for the generic prior.

    Returns
    -------
    Plan
    """
    t0 = time.perf_counter()
    if n < 1:
        raise CalibrationError("--poses must be at least 1")
    if criterion not in ("I", "D", "L"):
        raise CalibrationError(f"--criterion {criterion!r}: expected I, L or D")
    rng = np.random.default_rng(seed)
    checker = CollisionChecker(robot, srdf)
    q_cand, stats = candidate_poses(robot, candidates, rng, margin_deg, fixed, checker, floor_z)
    log.info(f"{len(q_cand)} candidates ({stats['rejected_collision']} draws in self-collision, "
        f"{stats['rejected_floor']} with the tip below z = {floor_z} m rejected)")
    model = _model_to_plan_for(robot, q_cand, effects, prior)
    design, M0 = _candidate_design(model, q_cand, q_from, noise_m, prior)
    K = len(q_cand)
    pick = greedy_exchange(design, n, criterion, M0)
    M_plan = M0 + design.information(design.rows[pick]) - np.eye(len(M0))
    start = None if q_from is None or not len(q_from) else q_from[-1]
    order = order_path(q_cand[pick], start)
    q_plan = q_cand[pick][order]
    rnd = _random_designs(design, M0, n, seed)
    summary = {
        "robot": robot.source_name, "tip": robot.tip, "n_poses": int(n),
        "n_from": 0 if q_from is None else int(len(q_from)),
        "criterion": {"name": CRITERIA[criterion], "key": criterion,
                      "value": design.loo_mse(M_plan, pick) if criterion == "L" else design.value(M_plan, criterion),
                      "unit": "-log det" if criterion == "D" else "m^2"},
        "effects": [e.label for e in model.effects], "n_parameters": len(design.names),
        "prior": None if prior is None else {"fleet": prior.source, "n_units": prior.n_units},
        "noise_sigma_mm": noise_m * 1e3,
        "predicted": _predicted_errors(design, M_plan, rnd, noise_m),
        "from_only_heldout_rms_mm": None if q_from is None else _rms_mm(design.mse(M0) + 3 * noise_m ** 2),
        "std": _stds_of(design, M_plan, rnd),
        "constraints": {"margin_deg": margin_deg, "fixed": {str(k): v for k, v in (fixed or {}).items()},
                        "floor_z_m": floor_z, "srdf": None if checker.srdf is None else str(checker.srdf),
                        "collision_pairs": checker.n_pairs, "disabled_at_home": checker.disabled_at_home},
        "candidates": {"n": int(K), "seed": seed, **stats},
        "path_length_rad": path_length(q_plan, start),
        "path_length_unordered_rad": path_length(q_cand[pick], start),
        "wall_s": time.perf_counter() - t0,
    }
    return Plan(q_plan, summary)


def _model_to_plan_for(robot: Robot, q_cand: np.ndarray, effects: str | None, prior) -> ArmModel:
    """The model the plan is for: a fleet prior's model, else :func:`planning_model` of ``effects``.

    Parameters
    ----------
    robot : Robot
    q_cand : ndarray, shape (K, n) [rad or m]
        The candidate poses (one station).
    effects : str or None
        As ``calibrate --effects``; refused with a fleet prior.
    prior : FleetPrior or None
    """
    if prior is not None:
        if effects is not None:
            raise CalibrationError("--prior: the plan is for the fleet's model; leave --effects out")
        return prior.model(robot, ("0",))
    return planning_model(robot, PoseSet(q=q_cand, station=np.zeros(len(q_cand), dtype=int)), effects)


def _candidate_design(model: ArmModel, q_cand: np.ndarray, q_from, noise_m: float, prior) -> tuple[Design, np.ndarray]:
    """The design of the candidates, and the information the poses already measured give.

    Parameters
    ----------
    model : ArmModel
    q_cand : ndarray, shape (K, n) [rad or m]
    q_from : ndarray, shape (M, n), or None
        Poses already measured.
    noise_m : float
        Measurement noise per axis [m].
    prior : FleetPrior or None

    Returns
    -------
    design : Design
        Its rows those of the candidates only.
    M0 : ndarray, shape (P, P)
        The prior's information plus that of ``q_from`` (:meth:`Design.information`).
    """
    q_all = q_cand if q_from is None else np.vstack([q_cand, q_from])
    design, _ = build_design(model, q_all, noise_m, fleet=prior)
    K = len(q_cand)
    rows_from = design.rows[K:]
    design.rows = design.rows[:K]
    M0 = design.information(rows_from)
    log.info(f"{len(design.names)} parameters planned for ({', '.join(e.label for e in model.effects)}; "
        "registration and tool unknown)")
    return design, M0


def _random_designs(design: Design, M0: np.ndarray, n: int, seed: int) -> list[np.ndarray]:
    """The information matrices of :data:`N_RANDOM_DESIGNS` random designs of ``n`` of the same
    candidates (seeded by ``seed + 1``), for comparison with the plan."""
    rs = np.random.default_rng(seed + 1)
    K = len(design.rows)
    return [M0 + design.information(design.rows[rs.choice(K, n, replace=False)]) - np.eye(len(M0))
            for _ in range(N_RANDOM_DESIGNS)]


def _rms_mm(mse_m2: float) -> float:
    """A mean squared error [m^2] as an RMS [mm]."""
    return float(np.sqrt(mse_m2) * 1e3)


def _predicted_errors(design: Design, M_plan: np.ndarray, rnd: list, noise_m: float) -> dict:
    """The plan's ``predicted`` summary: RMS errors [mm] of the calibrated model, and held out (its
    own noise added), for the plan and the random designs ``rnd``."""
    floor2 = 3 * noise_m ** 2
    mse_plan = design.mse(M_plan)
    mse_rand = np.array([design.mse(M) for M in rnd])
    return {
        "note": ("linearised at the nominal robot, Gaussian priors (the fit's MAP priors; registration "
                 "and tool vague), noise sigma per axis: RMS distance error of the calibrated model at "
                 "random feasible poses; 'heldout' adds the new measurement's own noise"),
        "plan_model_rms_mm": _rms_mm(mse_plan), "random_model_rms_mm": _rms_mm(mse_rand.mean()),
        "plan_heldout_rms_mm": _rms_mm(mse_plan + floor2), "random_heldout_rms_mm": _rms_mm(mse_rand.mean() + floor2),
        "random_heldout_rms_mm_range": [_rms_mm(mse_rand.min() + floor2), _rms_mm(mse_rand.max() + floor2)],
        "noise_floor_rms_mm": _rms_mm(floor2),
        "n_random_designs": N_RANDOM_DESIGNS,
    }


def _stds_of(design: Design, M_plan: np.ndarray, rnd: list) -> list[dict]:
    """Per parameter, its standard deviation (in its unit) under the prior, the plan and the random
    designs (their mean)."""
    std_plan, std_rand = design.std(M_plan), np.mean([design.std(M) for M in rnd], axis=0)
    return [{"name": nm, "unit": u, "prior": float(p), "plan": float(a), "random": float(b)}
            for nm, u, p, a, b in zip(design.names, design.units, design.prior, std_plan, std_rand)]


def plan_summary_path(out) -> Path:
    """``<out stem>.json``, the summary :func:`write_plan` writes beside the poses CSV ``out``."""
    return Path(out).with_suffix(".json")


def write_plan(plan: Plan, out, robot: Robot) -> Path:
    """``out`` (q1..qn, one pose a row) and ``<out stem>.json`` beside it, atomically and as one
    set (:func:`manipcal.io.files.output_files`: a failure or a kill leaves the earlier pair or
    the new one, never the new poses beside an earlier summary).

    Parameters
    ----------
    plan : Plan
    out : str or Path
        The poses CSV (q1..qn [rad, m for a prismatic joint]); not a ``.json`` name (the summary's).
    robot : Robot
        Names the columns (its joint count).

    Returns
    -------
    Path
        The JSON's path.
    """
    import errno
    import json

    from ..io.files import output_files, write_csv_atomic, write_text_atomic

    out = Path(out)
    side = plan_summary_path(out)
    if side == out:          # the summary would replace the poses just written
        raise CalibrationError(f"{out}: the poses file needs a suffix other than .json (the summary is "
                               f"written to {side.name} beside it), e.g. {out.with_suffix('.csv').name}")
    for path in (out, side):      # both before either is written: a failed run leaves neither
        if path.is_dir():
            raise IsADirectoryError(errno.EISDIR, "is a folder, expected a file name", str(path))
    header = [f"q{j}" for j in range(1, robot.n_joints + 1)]
    with output_files(out, side, command="plan") as (tmp_out, tmp_side):
        write_csv_atomic(tmp_out, header, [[repr(float(v)) for v in row] for row in plan.q])
        write_text_atomic(tmp_side, json.dumps(plan.summary, indent=1) + "\n")
    return side

