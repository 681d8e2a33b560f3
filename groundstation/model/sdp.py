"""The paper's best-response SDP (problem Q-bar), built once per topology with Parameters.

Variables: the moving robots' displacements ``D`` (m, 3), ``alpha`` and the squared
distance matrix ``Z`` (n, n). With x(k+1) = x(k) + S D:

* weights linearised at x(k) (eq. `weight`): ``w_ij(k+1) = w_ij(k) + w'(d_ij) e_ij^T
  (dx_i - dx_j)`` with ``e_ij`` the unit vector from j to i;
* the LMI ``L(k+1) >= alpha C``, written ``L(k+1) + n 11^T - alpha I >= 0``: on the
  all-ones direction both forms hold trivially (for alpha <= n^2), on its complement
  they are the same, and unlike ``L - alpha C`` (always singular along 1) this one has
  an interior and sparse rows;
* squared distances linearised (eq. `discretedistance`): ``Zlin_ij = Z_ij(k) +
  2 (x_i - x_j)(k)^T (dx_i - dx_j)``; own-team ``Z_ij >= d``; the EDM condition
  ``-C Z C >= 0``, ``Z_ii = 0``, imposed as ``Z = kappa(G)`` for a Gram matrix G >= 0
  (``edm="full"``), or only on small neighbourhoods (``edm="reduced"``, below).

The paper states ``Z = Zlin`` for every pair. Together with the EDM condition that
equality only admits displacements that are a linear map of the whole current
configuration (the Gram matrix of n > 4 points in 3-D is singular, and its
first-order change must stay PSD), which freezes any team whose partner team is
fixed. We therefore impose ``Z <= Zlin``: since ``||.||^2`` is convex, ``Zlin`` is a
lower bound of the true squared distance, so ``Z_ij >= d`` still guarantees the
true separation, and ``Z`` remains a Euclidean distance matrix.

The reduced EDM condition (a relaxation, docs/scale.md): for every mover i, the
robots ``N_i`` = i and its ``REDUCED_NEIGHBOURS`` nearest active robots (chosen at
every solve, so the problem is compiled once per topology) get their own squared
distances ``Z^i`` that must be an EDM, with ``Z^i_ab <= Zlin_ab`` (current distance
for two fixed robots) and ``Z^i_ab >= d`` for separated pairs; Schoenberg's form with
i at the origin makes that one k x k cone per mover instead of one n x n cone. Every
Z of the full condition restricts to feasible ``Z^i``, so the reduced feasible set
contains the full one; it loses the constraints on pairs that share no
neighbourhood and the consistency of ``Z^i`` between overlapping neighbourhoods.
The separation guarantee is unchanged: ``Zlin >= d`` on every separated pair holds
in all three modes.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.sparse as sp
from cvxpy.reductions.solvers.conic_solvers.clarabel_conif import CLARABEL

from groundstation.model.spec import EDM_MODES, edm_mode

SOLVER = cp.CLARABEL
#: Clarabel's statuses as cvxpy names them (cvxpy's own map for this solver).
CLARABEL_STATUS = dict(CLARABEL.STATUS_MAP)
#: Clarabel settings for every solve (none: its defaults); tests/golden/measure_spread.py
#: varies the tolerances here.
SOLVER_OPTIONS: dict = {}
__all__ = ["EDM_MODES", "REDUCED_NEIGHBOURS", "SOLVER", "BestResponseSdp", "Topology"]
#: Neighbours of each mover in the reduced EDM condition (its cones are k x k).
REDUCED_NEIGHBOURS = 6


@dataclass(frozen=True)
class Topology:
    """What fixes the problem's structure: n active robots, which move, who is separated.

    ``moving`` are local indices (0..n-1) of the robots that move; ``separated``
    are local index pairs (i < j, same team, at least one moving) with their minimum
    squared distance ``d`` in ``separation_m2``.
    """

    n: int
    moving: tuple[int, ...]
    separated: tuple[tuple[int, int], ...]
    separation_m2: tuple[float, ...]


class BestResponseSdp:
    """One compiled SDP; :meth:`solve` sets the Parameters and re-solves.

    Parameters
    ----------
    topology : Topology
        Sizes and index sets; a new topology needs a new instance.
    edm : bool or str
        "full" (or True, the default): the paper's EDM condition on Z. "reduced":
        the EDM condition on each mover's neighbourhood only (a relaxation, see the
        module notes; about as fast as "off" at 25+25). "off" (or False): Z is only
        bounded by the linearised distances. The separation guarantee is the same
        in all three.
    subspace : int
        0 (default, the paper): the LMI on the whole complement of 1. k > 0: only on
        the span of the k lowest non-trivial eigenvectors of L(k), a k x k LMI
        instead of n x n (the bundle idea of eigenvalue optimisation): a relaxation
        that can let eigenvalues outside the span fall, which the true-lambda_2 check
        of every step catches; ~100x faster at 25+25.
    regularisation : float
        Weight of ``sum ||D_i||^2`` subtracted from alpha, so that robots with
        nothing to gain stay where they are instead of drifting inside the step
        bound (lambda_2 per square metre; small against lambda_2 gains).
    """

    def __init__(self, topology: Topology, regularisation: float = 1e-5,
                 edm: bool | str = True, subspace: int = 0) -> None:
        self.topology = topology
        self.edm = edm_mode(edm)
        # 0 < k < n - 1: the LMI on the k lowest non-trivial eigenvectors of L(k) only
        self.k = subspace if 0 < subspace < topology.n - 1 else 0
        n, moving = topology.n, np.array(topology.moving, dtype=int)
        m = len(moving)
        is_moving = np.zeros(n, dtype=bool)
        is_moving[moving] = True
        iu, ju = np.triu_indices(n, 1)
        touch = is_moving[iu] | is_moving[ju]
        self.pair_i, self.pair_j = iu[touch], ju[touch]
        self.rest_i, self.rest_j = iu[~touch], ju[~touch]
        pm = len(self.pair_i)
        local = -np.ones(n, dtype=int)
        local[moving] = np.arange(m)
        # P maps displacements D (m, 3) to pair differences dx_i - dx_j (pm, 3).
        p = np.zeros((pm, m))
        for r, (i, j) in enumerate(zip(self.pair_i, self.pair_j, strict=True)):
            if local[i] >= 0:
                p[r, local[i]] += 1.0
            if local[j] >= 0:
                p[r, local[j]] -= 1.0
        # vec(Delta L) = lap_map @ dw: each pair adds dw (a_e a_e^T) to the Laplacian.
        rows, vals, cols = [], [], []
        for r, (i, j) in enumerate(zip(self.pair_i, self.pair_j, strict=True)):
            for a, b, v in ((i, i, 1.0), (j, j, 1.0), (i, j, -1.0), (j, i, -1.0)):
                rows.append(a + b * n)
                cols.append(r)
                vals.append(v)
        lap_map = sp.csr_matrix((vals, (rows, cols)), shape=(n * n, pm))
        self.shift = float(n)

        self.D = cp.Variable((m, 3), name="D")
        self.alpha = cp.Variable(name="alpha")
        self.grad = cp.Parameter((pm, 3), name="slope_unit")
        self.diff = cp.Parameter((pm, 3), name="x_diff")
        self.z_pairs = cp.Parameter(pm, name="Z_moving_pairs")
        self.z_rest = cp.Parameter(len(self.rest_i), name="Z_fixed_pairs")
        self.step = cp.Parameter(m, nonneg=True, name="step_m")
        self.z_low = cp.Parameter(m, name="dz_low")
        self.z_high = cp.Parameter(m, name="dz_high")

        dpair = p @ self.D
        cons: list = []
        if self.k:
            k = self.k
            # dw as a variable keeps (parameter @ dw) DPP: the per-pair k x k blocks
            # (B^T a_e)(B^T a_e)^T are parameters, as the eigenvectors B change each step
            dw = cp.Variable(pm, name="dw")
            cons.append(dw == cp.sum(cp.multiply(self.grad, dpair), axis=1))
            self.blocks = cp.Parameter((k * k, pm), name="pair_blocks")
            self.base = cp.Parameter((k, k), symmetric=True, name="BtLB")
            lmi = self.base + cp.reshape(self.blocks @ dw, (k, k), order="F") \
                - self.alpha * np.eye(k)
        else:
            dw = cp.sum(cp.multiply(self.grad, dpair), axis=1)
            self.base = cp.Parameter((n, n), symmetric=True, name="L_plus_shift")
            lmi = self.base + cp.reshape(lap_map @ dw, (n, n), order="F") - self.alpha * np.eye(n)
        zlin = self.z_pairs + 2.0 * cp.sum(cp.multiply(self.diff, dpair), axis=1)
        cons += [
            lmi >> 0,
            cp.norm(self.D, 2, axis=1) <= self.step,
            self.D[:, 2] >= self.z_low,
            self.D[:, 2] <= self.z_high,
        ]
        sep_i = np.array([s[0] for s in topology.separated], dtype=int)
        sep_j = np.array([s[1] for s in topology.separated], dtype=int)
        sep_d = np.array(topology.separation_m2, dtype=float)
        if self.edm == "reduced":
            cons += self._reduced_edm(m, sep_i, sep_j, sep_d)
        if self.edm == "full":
            # Z as the EDM of a Gram matrix G >= 0 (Schoenberg: the same set as -CZC >= 0,
            # Z_ii = 0), which keeps the constraint rows sparse.
            self.G = cp.Variable((n, n), PSD=True, name="G")

            def z_of(i, j):
                return cp.diag(self.G)[i] + cp.diag(self.G)[j] - 2.0 * self.G[i, j]

            cons.append(z_of(self.pair_i, self.pair_j) <= zlin)
            if len(self.rest_i):
                cons.append(z_of(self.rest_i, self.rest_j) <= self.z_rest)
            if len(sep_i):
                cons.append(z_of(sep_i, sep_j) >= sep_d)
        elif len(sep_i):  # Zlin >= d on separated pairs ("reduced": also in its cones)
            where = {(int(i), int(j)): r for r, (i, j) in
                     enumerate(zip(self.pair_i, self.pair_j, strict=True))}
            rows_sep = np.array([where[(int(i), int(j))] for i, j in zip(sep_i, sep_j, strict=True)])
            cons.append(zlin[rows_sep] >= sep_d)
        objective = cp.Maximize(self.alpha - regularisation * cp.sum_squares(self.D))
        self.problem = cp.Problem(objective, cons)

    def _reduced_edm(self, m: int, sep_i: np.ndarray, sep_j: np.ndarray,
                     sep_d: np.ndarray) -> list:
        """The per-mover EDM cones; their members are Parameters set by :meth:`solve`."""
        n = self.topology.n
        k = min(REDUCED_NEIGHBOURS, n - 1)
        s = k + 1  # slot 0 is the mover, slots 1..k its nearest robots
        ia, ib = np.triu_indices(s, 1)
        npc = len(ia)
        self.slot_a, self.slot_b, self.k_edm = ia, ib, k
        self.sep_m2 = {(int(i), int(j)): float(d) for i, j, d in
                       zip(sep_i, sep_j, sep_d, strict=True)}
        pair = {(int(a), int(b)): r for r, (a, b) in enumerate(zip(ia, ib, strict=True))}
        # Schoenberg with slot 0 at the origin: M_ab = (Z_0a + Z_0b - Z_ab) / 2
        rows, cols, vals = [], [], []
        for a in range(1, s):
            for b in range(1, s):
                r = (a - 1) + (b - 1) * k
                terms = ((pair[(0, a)], 1.0),) if a == b else (
                    (pair[(0, a)], 0.5), (pair[(0, b)], 0.5), (pair[(min(a, b), max(a, b))], -0.5))
                for c, v in terms:
                    rows.append(r)
                    cols.append(c)
                    vals.append(v)
        gram = sp.csr_matrix((vals, (rows, cols)), shape=(k * k, npc))
        # slot differences of every neighbourhood (block diagonal, constant)
        diff = sp.lil_matrix((npc, s))
        diff[np.arange(npc), ia] = 1.0
        diff[np.arange(npc), ib] = -1.0
        blocks = sp.block_diag([diff.tocsr()] * m, format="csr")
        self.sel = cp.Parameter((m * s, m), name="neighbourhood_members")
        self.c_diff = cp.Parameter((m * npc, 3), name="neighbourhood_x_diff")
        self.c_z = cp.Parameter(m * npc, name="neighbourhood_Z")
        self.c_low = cp.Parameter(m * npc, nonneg=True, name="neighbourhood_separation")
        y = cp.Variable((m * s, 3), name="neighbourhood_D")
        zc = cp.Variable(m * npc, name="neighbourhood_Z_edm")
        cons = [y == self.sel @ self.D,
                zc <= self.c_z + 2.0 * cp.sum(cp.multiply(self.c_diff, blocks @ y), axis=1),
                zc >= self.c_low]
        for c in range(m):
            block = cp.reshape(gram @ zc[c * npc:(c + 1) * npc], (k, k), order="F")
            cons.append(block >> 0)
        return cons

    def _set_neighbourhoods(self, x: np.ndarray) -> None:
        """Members of every mover's neighbourhood at positions x: it and its k nearest."""
        moving = np.array(self.topology.moving, dtype=int)
        m, n, k = len(moving), self.topology.n, self.k_edm
        local = -np.ones(n, dtype=int)
        local[moving] = np.arange(m)
        dist = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
        sel = np.zeros((m, k + 1, m))
        members = np.zeros((m, k + 1), dtype=int)
        for c, i in enumerate(moving):
            order = np.argsort(dist[i], kind="stable")
            members[c] = np.concatenate([[i], order[order != i][:k]])
            for slot, g in enumerate(members[c]):
                if local[g] >= 0:
                    sel[c, slot, local[g]] = 1.0
        ga, gb = members[:, self.slot_a].ravel(), members[:, self.slot_b].ravel()
        _put(self.sel, sel.reshape(m * (k + 1), m))
        _put(self.c_diff, x[ga] - x[gb])
        _put(self.c_z, np.sum((x[ga] - x[gb]) ** 2, axis=1))
        _put(self.c_low, np.array([self.sep_m2.get((min(a, b), max(a, b)), 0.0)
                                     for a, b in zip(ga, gb, strict=True)]))

    def forget(self) -> None:
        """Drop the solver cvxpy keeps for warm updates (the next solve builds a new one)."""
        self.problem._solver_cache.clear()

    def is_dpp(self) -> bool:
        """True if re-solving with new Parameter values skips recompilation."""
        return self.problem.is_dcp(dpp=True)

    def solve(self, positions_m: np.ndarray, weights: np.ndarray, slopes: np.ndarray,
              step_m: np.ndarray, dz_low_m: np.ndarray, dz_high_m: np.ndarray
              ) -> tuple[str, np.ndarray | None, float, float]:
        """Solve for the moving robots' displacements.

        Parameters
        ----------
        positions_m : numpy.ndarray
            (n, 3) positions x(k) of the active robots.
        weights : numpy.ndarray
            (n, n) link weights w(k) as the planner believes them (cut links 0).
        slopes : numpy.ndarray
            (n, n) ``dw/dd`` at x(k) (0 where a link is cut).
        step_m : numpy.ndarray
            (m,) per-robot step bound of the moving robots.
        dz_low_m, dz_high_m : numpy.ndarray
            (m,) allowed vertical displacement (altitude band minus current z).

        Returns
        -------
        status : str
            cvxpy's status, "solver_error", or "invalid input (...)" for a value that is
            not finite or a negative step bound.
        displacement : numpy.ndarray or None
            (m, 3) displacements when a solution was found.
        alpha : float
            The SDP's objective alpha (nan without a solution).
        solver_s : float
            The solver's own time in seconds.
        """
        try:
            self._set_parameters(positions_m, weights, slopes, step_m, dz_low_m, dz_high_m)
        except ValueError as exc:  # not finite, or a negative step: no question to ask
            return f"invalid input ({exc})", None, float("nan"), 0.0
        try:
            with warnings.catch_warnings():  # an inaccurate solution is reported by status
                warnings.simplefilter("ignore", UserWarning)
                raw = self._solve_compiled()
        except cp.error.SolverError:
            return "solver_error", None, float("nan"), 0.0
        status = CLARABEL_STATUS.get(str(raw.status), cp.SOLVER_ERROR)
        self.iterations = int(raw.iterations)
        solver_s = float(raw.solve_time or 0.0)
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or raw.x is None:
            return status, None, float("nan"), solver_s
        x = np.asarray(raw.x)
        d0, a0 = self._columns
        disp = x[d0:d0 + self.D.size].reshape(self.D.shape, order="F")
        return status, disp.copy(), float(x[a0]), solver_s


    def _set_parameters(self, positions_m, weights, slopes, step_m, dz_low_m, dz_high_m) -> None:
        """The Parameters of :meth:`solve`'s question (ValueError if one is not finite)."""
        x = np.asarray(positions_m, dtype=float)
        lap = np.diag(weights.sum(axis=1)) - weights
        if self.k:
            vals, vecs = np.linalg.eigh(_sym(lap))
            b = vecs[:, 1:self.k + 1]
            be = b[self.pair_i] - b[self.pair_j]  # (pm, k): B^T a_e per pair
            _put(self.blocks, np.einsum("pi,pj->jip", be, be).reshape(self.k * self.k, -1))
            _put(self.base, np.diag(vals[1:self.k + 1]))
        else:
            _put(self.base, _sym(lap) + self.shift)
        dvec = x[self.pair_i] - x[self.pair_j]
        dist = np.linalg.norm(dvec, axis=1)
        unit = np.divide(dvec, dist[:, None], out=np.zeros_like(dvec), where=dist[:, None] > 0)
        _put(self.grad, slopes[self.pair_i, self.pair_j][:, None] * unit)
        _put(self.diff, dvec)
        _put(self.z_pairs, dist**2)
        if len(self.rest_i):
            _put(self.z_rest, np.sum((x[self.rest_i] - x[self.rest_j]) ** 2, axis=1))
        if self.edm == "reduced":
            self._set_neighbourhoods(x)
        _put(self.step, np.asarray(step_m, dtype=float))
        _put(self.z_low, np.minimum(np.asarray(dz_low_m, dtype=float), 0.0))
        _put(self.z_high, np.maximum(np.asarray(dz_high_m, dtype=float), 0.0))

    def _solve_compiled(self):
        """Clarabel's raw answer for the Parameters' current values.

        What ``Problem.solve`` does on a compiled DPP problem (the same data, the same
        solver object updated in place, so the same answer bit for bit), without the
        work this planner does not use: the cache key, and unpacking every variable and
        every constraint's dual (a third of cvxpy's time per solve).
        """
        problem = self.problem
        if problem._cache.param_prog is None:  # the first solve compiles
            problem.get_problem_data(SOLVER)
            cols = problem._cache.param_prog.var_id_to_col
            self._columns = (cols[self.D.id], cols[self.alpha.id])
        chain = problem._cache.solving_chain
        for reduction in chain.reductions:
            reduction.update_parameters(problem)
        data, _ = chain.solver.apply(problem._cache.param_prog)
        return chain.solve_via_data(problem, data, warm_start=True,
                                    solver_opts=dict(SOLVER_OPTIONS))


def _put(param: cp.Parameter, value) -> None:
    """Set a Parameter the solver reads: cvxpy's setter checks every attribute by
    projecting the value (a fifth of its time per solve); the values here are computed by
    :meth:`BestResponseSdp.solve`, so the shape, finiteness and sign are checked alone."""
    value = np.asarray(value, dtype=float)
    if value.shape != param.shape or not np.all(np.isfinite(value)):
        raise ValueError(f"parameter {param.name()}: shape {value.shape} (expected "
                         f"{param.shape}) or values not finite")
    if param.is_nonneg() and np.any(value < 0):
        raise ValueError(f"parameter {param.name()} must be non-negative")
    param.save_value(value)


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + a.T)
