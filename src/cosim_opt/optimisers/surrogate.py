"""A surrogate-assisted optimiser for expensive FMUs: fewer simulations for the same front.

A Gaussian process per objective and per constraint (scikit-learn) learns from every
successful evaluation; each round, NSGA-II on the models' prediction finds a predicted
front, and a batch is chosen from it by greedy hypervolume improvement over the evaluated
front, each pick believed (added with its predicted values) before the next. The start is
a scrambled Sobol design. Failed designs teach the models nothing, but every evaluated
design, failed or not, keeps proposals at least `min_distance` (in the unit box) away.

A round is a pure function of the seed, the round number and the evaluations told so far,
so a run resumed from its last saved state proposes what the uninterrupted run would.

`propose` is the asynchronous form (optimisers.asynchronous): a few designs at a time while
others are still simulating. The pending designs are believed (kriging believer): the models
condition on them at their predicted mean, their predicted values join the front the batch
must improve, and no proposal comes near one. A proposal is a pure function of the seed, its
number, the evaluations told and the designs pending (and of the state the proposals before
it left: the fitted hyperparameters, the inner search's last population).
The cost of a round does not grow with the number of evaluations: the models condition on
at most `max_conditioning` designs (the best Pareto ranks first), and their hyperparameters
are fitted only when the number of evaluations has doubled, on at most `max_fitting`
designs, starting from the previous fit.
"""
from __future__ import annotations

import pickle
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cosim_opt.optimisers.pareto import feasible_front, non_dominated, succeeded
from cosim_opt.optimisers.protocol import Known
from cosim_opt.optimisers.settings import SurrogateSettings
from cosim_opt.problem.records import Evaluation


@dataclass
class _Pending:
    U: np.ndarray  # the proposed batch in the unit box
    predicted: np.ndarray | None  # its predicted objectives (None for the Sobol start)


@dataclass
class Surrogate:
    """Ask for a batch, tell its evaluations; picklable between rounds (no fitted model kept).

    Failed designs, and designs whose values are not all finite, teach the models nothing."""

    keeps_population = False  # what it holds is the evaluated front, all of it in the store

    xl: np.ndarray
    xu: np.ndarray
    n_objectives: int
    n_constraints: int
    seed: int
    settings: SurrogateSettings = field(default_factory=SurrogateSettings)
    round: int = 0
    evaluations: list[Evaluation] = field(default_factory=list)
    kernels: list[Any] | None = None  # fitted hyperparameters, one kernel per modelled column
    fitted_at: int = 0  # evaluations when they were fitted
    inner_population: np.ndarray | None = None
    model_error: float | None = None  # of the last batch told: median |simulated - predicted| / |simulated|
    pending: _Pending | None = None
    started: int = 0  # of the Sobol start, the designs `propose` has handed out
    # the inner NSGA-II orders tied designs stably (optimisers.ties); False: as pymoo does, for
    # the replay of a run stored before the order was recorded (a state saved then lacks it: True)
    stable_ties: bool = True

    def order_ties(self, stable: bool) -> None:
        self.stable_ties = stable

    def __getstate__(self) -> dict[str, Any]:
        # what it saves between rounds: the evaluations are the store's, handed back on resume
        return {**self.__dict__, "evaluations": []}

    def state(self) -> bytes:
        return pickle.dumps(self)

    def resumed(self, told: list[Evaluation]) -> None:
        self.evaluations = list(told)

    # -- the asynchronous driver's (protocol.Asynchronous): a proposal is a round of its own
    proposals = property(lambda self: int(self.round))
    record_size = property(lambda self: int(self.settings.batch_size))
    start_size = property(lambda self: int(self.settings.initial_designs))

    def told(self, evaluation: Evaluation) -> None:
        self.evaluations.append(evaluation)

    def members(self, known: Known | None = None) -> list[Evaluation]:
        """What it holds: the evaluated feasible non-dominated designs."""
        return self.population

    # -- the ask/tell protocol ---------------------------------------------------------
    def ask(self, limit: int | None = None) -> np.ndarray:
        """The next batch (at most `limit` designs), in the variables' own units."""
        first = self.round == 0
        q = self.settings.initial_designs if first else self.settings.batch_size
        q = q if limit is None else min(q, limit)
        rng = np.random.default_rng([self.seed, self.round])
        if first:
            self.pending = _Pending(self._initial(q, rng), None)
        else:
            self.pending = self._propose(q, rng)
        return np.asarray(self.xl + self.pending.U * (self.xu - self.xl))

    def tell(self, evaluations: list[Evaluation]) -> None:
        self.model_error = None
        if self.pending is not None and self.pending.predicted is not None:
            ok = [i for i, e in enumerate(evaluations) if succeeded(e)]
            if ok:
                self.model_error = model_error(np.array([evaluations[i].f for i in ok]), self.pending.predicted[ok])
        self.evaluations.extend(evaluations)
        self.pending = None
        self.round += 1

    def propose(self, q: int, pending: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """Asynchronous: the next (at most) q designs, in the variables' own units, while the
        rows of `pending` are simulating, learning from self.evaluations (all told so far); and
        their predicted objectives (None for the start's). The Sobol start is handed out first,
        in order, whatever is pending; then each proposal is a round of its own."""
        number, self.round = self.round, self.round + 1
        n_start = self.settings.initial_designs
        if self.started < n_start:
            U = self._initial(n_start, np.random.default_rng([self.seed, 0]))[self.started:self.started + q]
            self.started += len(U)
            return self.xl + U * (self.xu - self.xl), None
        # the inner search's work per design proposed stays the rounds' (30 generations a batch):
        # it goes on from the last proposal's population, which one more evaluation hardly moves
        generations = max(2, -(-self.settings.inner_generations * q // self.settings.batch_size))
        proposal = self._propose(q, np.random.default_rng([self.seed, number]),
                                 self._unit(np.asarray(pending, dtype=float).reshape(-1, len(self.xl))),
                                 min(generations, self.settings.inner_generations))
        return self.xl + proposal.U * (self.xu - self.xl), proposal.predicted

    @property
    def population(self) -> list[Evaluation]:
        """What the optimiser holds: the evaluated feasible non-dominated designs."""
        return [self.evaluations[i] for i in feasible_front(self.evaluations)]

    # -- the start ---------------------------------------------------------------------
    def _initial(self, q: int, rng: np.random.Generator) -> np.ndarray:
        from scipy.stats import qmc
        d = len(self.xl)
        corners = np.empty((0, d))
        if 2 ** d <= q // 2:  # few enough to take them all: the extremes of such problems often lie there
            corners = np.array(np.meshgrid(*[[0.0, 1.0]] * d, indexing="ij")).reshape(d, -1).T
        n = q - len(corners)
        sobol = qmc.Sobol(d, scramble=True, seed=rng).random_base2(max(0, int(np.ceil(np.log2(max(n, 1))))))
        return np.vstack([corners, sobol[:n]])

    # -- a round -----------------------------------------------------------------------
    def _unit(self, X: np.ndarray) -> np.ndarray:
        return np.asarray((X - self.xl) / (self.xu - self.xl))

    def _propose(self, q: int, rng: np.random.Generator, pending: np.ndarray | None = None,
                 generations: int | None = None) -> _Pending:
        """A batch of q (in the unit box); `pending`: designs in flight (unit box), believed;
        `generations` of the inner search (None: the settings')."""
        d = len(self.xl)
        pending = np.empty((0, d)) if pending is None else pending
        evaluated = _canonical(self.evaluations)  # the order they were stored in is the workers'
        ok = [e for e in evaluated if succeeded(e)]
        U_all = np.vstack([self._unit(np.array([e.x for e in evaluated]).reshape(-1, d)), pending])
        if len(ok) < 2:  # nothing to learn from yet: space-filling points away from the failures
            return _Pending(np.array(_spread(rng.random((256, len(self.xl))), U_all, q, self.settings.min_distance)),
                            None)
        U = self._unit(np.array([e.x for e in ok]))
        F = np.array([e.f for e in ok])
        Y = np.column_stack([F, np.array([e.g for e in ok]).reshape(len(ok), -1)]) if self.n_constraints else F
        front = feasible_front(ok)
        model = self._model(U, Y, rng)
        believed = np.empty((0, self.n_objectives))
        if len(pending):  # as if evaluated at their predicted values
            predicted = model.predict(pending)[0]
            model = model.believing(pending, predicted)
            believed = predicted[np.all(predicted[:, self.n_objectives:] <= 0, axis=1), :self.n_objectives]
        candidates = self._inner_search(model, U[front], rng, generations or self.settings.inner_generations)
        mean, _ = model.predict(candidates)
        feasible = np.all(mean[:, self.n_objectives:] <= 0, axis=1)
        chosen = _select(candidates[feasible], mean[feasible, :self.n_objectives], U_all, F[front],
                         q, self.settings.min_distance, believed)
        if len(chosen) < q:  # the prediction has no more to offer: spread the rest
            rest = _spread(rng.random((256, len(self.xl))), np.vstack([U_all, *chosen]) if chosen else U_all,
                           q - len(chosen), self.settings.min_distance)
            chosen.extend(rest)
        batch = np.array(chosen).reshape(-1, len(self.xl))
        return _Pending(batch, model.predict(batch)[0][:, :self.n_objectives])

    def _model(self, U: np.ndarray, Y: np.ndarray, rng: np.random.Generator) -> "_Models":
        s = self.settings
        kernels = self.kernels
        if kernels is None or len(U) >= 2 * self.fitted_at:
            subset = _best_ranked(Y[:, :self.n_objectives], s.max_fitting, rng)
            kernels = self.kernels = _fit_kernels(U[subset], Y[subset], kernels, int(rng.integers(2 ** 31)))
            self.fitted_at = len(U)
        conditioning = _best_ranked(Y[:, :self.n_objectives], s.max_conditioning, rng)
        return _Models(U[conditioning], Y[conditioning], kernels)

    def _inner_search(self, model: "_Models", front: np.ndarray, rng: np.random.Generator,
                      generations: int) -> np.ndarray:
        """NSGA-II on the prediction, started from the evaluated front and the last round's population."""
        from pymoo.algorithms.moo.nsga2 import NSGA2
        from pymoo.core.problem import Problem
        from pymoo.optimize import minimize

        s = self.settings
        n_obj, n_constr, confidence = self.n_objectives, self.n_constraints, s.confidence

        class Predicted(Problem):  # type: ignore[misc]  # pymoo has no type hints: Problem is Any
            def _evaluate(self, X: np.ndarray, out: dict[str, Any], *args: Any, **kwargs: Any) -> None:
                mean, std = model.predict(X, with_std=confidence > 0)
                values = mean - confidence * std if confidence > 0 else mean
                out["F"] = values[:, :n_obj]
                if n_constr:
                    out["G"] = mean[:, n_obj:]

        start = front
        if self.inner_population is not None:
            start = np.vstack([start, self.inner_population])
        start = np.unique(start, axis=0)
        if len(start) > s.inner_pop_size:
            start = start[np.sort(rng.choice(len(start), s.inner_pop_size, replace=False))]
        start = np.vstack([start, rng.random((s.inner_pop_size - len(start), len(self.xl)))])
        d = len(self.xl)
        problem = Predicted(n_var=d, n_obj=n_obj, n_ieq_constr=n_constr, xl=np.zeros(d), xu=np.ones(d))
        from pymoo.operators.survival.rank_and_crowding import RankAndCrowding

        from cosim_opt.optimisers.duplicates import SortedDuplicates
        from cosim_opt.optimisers.ties import StableRankAndCrowding
        survival = StableRankAndCrowding() if self.stable_ties else RankAndCrowding()
        inner = NSGA2(pop_size=s.inner_pop_size, sampling=start, survival=survival,
                      eliminate_duplicates=SortedDuplicates())
        result = minimize(problem, inner, ("n_gen", generations), seed=int(rng.integers(2 ** 31)), verbose=False)
        self.inner_population = result.pop.get("X")
        return self.inner_population


class _Models:
    """One Gaussian process per column of Y, with fixed hyperparameters (scikit-learn kernels).

    The posterior is written out (one Cholesky factor per column, y normalised as scikit-learn's
    normalize_y does): scikit-learn's fit would factorise twice, once more for the likelihood,
    which is not needed here; tests pin it to GaussianProcessRegressor's prediction."""

    def __init__(self, U: np.ndarray, Y: np.ndarray, kernels: list[Any]):
        from scipy.linalg import cho_factor, cho_solve
        self.U, self.Y, self.kernels = U, Y, kernels
        self.offset = Y.mean(axis=0)
        std = Y.std(axis=0)
        self.scale = np.where(std > 0, std, 1.0)
        Z = (Y - self.offset) / self.scale
        self.factors, self.alphas = [], []
        for j, kernel in enumerate(kernels):
            K = kernel(U)
            K[np.diag_indices_from(K)] += 1e-10  # scikit-learn's default jitter (alpha)
            factor = cho_factor(K, lower=True, check_finite=False)
            self.factors.append(factor)
            self.alphas.append(cho_solve(factor, Z[:, j], check_finite=False))

    def believing(self, U: np.ndarray, Y: np.ndarray) -> "_Models":
        """These models conditioned on U too, as if evaluated at Y (their predicted values)."""
        return _Models(np.vstack([self.U, U]), np.vstack([self.Y, Y]), self.kernels)

    def predict(self, U: np.ndarray, with_std: bool = False) -> tuple[np.ndarray, np.ndarray]:
        from scipy.linalg import solve_triangular
        means, stds = [], []
        for j, kernel in enumerate(self.kernels):
            cross = kernel(U, self.U)
            means.append(cross @ self.alphas[j] * self.scale[j] + self.offset[j])
            if with_std:
                v = solve_triangular(self.factors[j][0], cross.T, lower=True, check_finite=False)
                variance = np.maximum(kernel.diag(U) - np.einsum("ij,ij->j", v, v), 0.0)
                stds.append(np.sqrt(variance) * self.scale[j])
        mean = np.column_stack(means)
        return mean, (np.column_stack(stds) if with_std else np.zeros_like(mean))


def _fit_kernels(U: np.ndarray, Y: np.ndarray, previous: list[Any] | None, seed: int) -> list[Any]:
    """Maximum-likelihood hyperparameters per column, from the previous ones when there are."""
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

    d = U.shape[1]
    kernels = []
    for j in range(Y.shape[1]):
        kernel = previous[j] if previous is not None else \
            ConstantKernel(1.0, (1e-3, 1e3)) * Matern(np.full(d, 0.5), (1e-2, 1e2), nu=2.5) + \
            WhiteKernel(1e-6, (1e-10, 1e-2))
        gp = GaussianProcessRegressor(kernel=kernel, normalize_y=True, random_state=seed,
                                      n_restarts_optimizer=0 if previous is not None else 2)
        with warnings.catch_warnings():  # a hyperparameter at its bound is no error: the fit is still the best found
            warnings.simplefilter("ignore", ConvergenceWarning)
            kernels.append(gp.fit(U, Y[:, j]).kernel_)
    return kernels


def model_error(F: np.ndarray, predicted: np.ndarray) -> float:
    """How far the models were off: median |simulated - predicted| / |simulated| over F's values."""
    return float(np.median(np.abs(F - predicted) / np.maximum(np.abs(F), 1e-12)))


def _canonical(evaluations: list[Evaluation]) -> list[Evaluation]:
    if not evaluations:  # the start all in flight: nothing told yet
        return []
    X = np.array([e.x for e in evaluations])
    return [evaluations[i] for i in np.lexsort(X.T[::-1])]


def _best_ranked(F: np.ndarray, size: int, rng: np.random.Generator) -> np.ndarray:
    """Indices of at most `size` rows: the best Pareto ranks first, ties in a seeded random order."""
    if len(F) <= size:
        return np.arange(len(F))
    from moocore import pareto_rank
    order = np.lexsort((rng.random(len(F)), pareto_rank(F)))
    return np.sort(order[:size])


def _select(U: np.ndarray, F: np.ndarray, evaluated: np.ndarray, front: np.ndarray, q: int,
            min_distance: float, believed: np.ndarray | None = None) -> list[np.ndarray]:
    """Greedy hypervolume improvement of the predicted F over the evaluated front and the
    `believed` values of the designs pending, each pick added to the front before the next;
    candidates near an evaluated, pending (in `evaluated`) or picked design dropped.

    A candidate's gain can only shrink as picks join the front, so a stale gain bounds the
    fresh one (lazy greedy): few gains are computed again after the first pass."""
    import heapq
    if len(U) == 0:
        return []
    if len(front) == 0:  # nothing feasible evaluated yet: improve on the candidates' own front
        front = F[non_dominated(F)]
    ideal, nadir = front.min(axis=0), front.max(axis=0)
    span = np.where(nadir > ideal, nadir - ideal, 1.0)
    ref = np.full(F.shape[1], 1.1)
    R = (front - ideal) / span
    if believed is not None and len(believed):
        R = np.vstack([R, (believed - ideal) / span])
    C = (F - ideal) / span
    alive = _far_from(U, evaluated, min_distance)
    heap = [(-gain, i) for i in np.flatnonzero(alive) if (gain := _gain(C[i], R, ref)) > 0]
    heapq.heapify(heap)
    chosen: list[np.ndarray] = []
    while heap and len(chosen) < q:
        _, i = heapq.heappop(heap)
        if not alive[i]:
            continue
        gain = _gain(C[i], R, ref)
        if gain <= 0:
            continue
        if heap and gain < -heap[0][0]:
            heapq.heappush(heap, (-gain, i))
            continue
        chosen.append(U[i])
        R = np.vstack([R, C[i]])  # believed: its predicted values join the front
        alive &= _far_from(U, U[i][None, :], min_distance)
    return chosen


def _gain(c: np.ndarray, R: np.ndarray, ref: np.ndarray) -> float:
    """Hypervolume that point c adds to the set R: its box to ref less the part R already
    dominates (the hypervolume of R limited to c's box)."""
    from moocore import hypervolume, is_nondominated
    if np.any(c >= ref):
        return 0.0
    limited = np.maximum(R, c)
    limited = limited[np.all(limited < ref, axis=1)]
    if len(limited) and np.any(np.all(limited <= c, axis=1)):
        return 0.0  # c is dominated (or equalled) by the front
    if len(limited):
        limited = limited[is_nondominated(limited)]
    return float(np.prod(ref - c) - (hypervolume(limited, ref=ref) if len(limited) else 0.0))


def _far_from(U: np.ndarray, others: np.ndarray, min_distance: float) -> np.ndarray:
    if len(others) == 0:
        return np.ones(len(U), bool)
    distance = np.sqrt(((U[:, None, :] - others[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
    return np.asarray(distance >= min_distance)


def _spread(candidates: np.ndarray, evaluated: np.ndarray, q: int, min_distance: float) -> list[np.ndarray]:
    """Greedy maximin: each pick the candidate farthest from everything evaluated or picked."""
    chosen: list[np.ndarray] = []
    others = evaluated.reshape(-1, candidates.shape[1])
    for _ in range(q):
        if len(others):
            distance = np.sqrt(((candidates[:, None, :] - others[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
        else:
            distance = np.ones(len(candidates))
        best = int(np.argmax(distance))
        if distance[best] < min_distance:
            break
        chosen.append(candidates[best])
        others = np.vstack([others, candidates[best]])
    return chosen
