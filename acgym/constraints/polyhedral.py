"""A user's own polyhedral constraint ``G(s) a <= h(s)``, with a batched exact projection.

The projection onto ``{a : G(s) a <= h(s), -1 <= a <= 1}`` is the dual active-set method of
``acgym.constraints._polyhedral_kernels`` (numba, for numpy arrays and CPU tensors) or its
lock-step twin ``acgym.constraints._polyhedral_torch`` (tensors on other devices), for all
(state, action) pairs at once. Rows the method cannot certify (KKT check failed or step cap
reached, neither seen on random instances) are solved again by the reference QP; rows whose set
it finds empty are confirmed by a linear program and raise ``InfeasibleConstraintError``.
"""

from __future__ import annotations

import numpy as np

from acgym.constraints import _backend as B
from acgym.constraints.base import Constraint
from acgym.errors import InfeasibleConstraintError, InvalidConstraintError


class _EmptyAt(InfeasibleConstraintError):
    """Raised inside ``_project_fast`` with the flat row index; ``project`` adds its shape."""

    def __init__(self, row: int, obs_row, count: int, total: int):
        super().__init__(row)
        self.row, self.obs_row, self.count, self.total = row, obs_row, count, total


class Polyhedral(Constraint):
    """``G(s) a <= h(s)`` (intersected with the action box), constant or state-dependent.

    Args:
        act_dim: action size ``n``.
        G: ``(m, act_dim)`` matrix, or a callable of the observation (see ``batched``).
        h: ``(m,)`` vector, or a callable of the observation.
        obs_dim: observation size, required when ``G`` or ``h`` is a callable; the callables
            receive the observation's first ``obs_dim`` entries.
        batched: how the callables are called. ``False``: one observation at a time, a
            numpy row ``obs (obs_dim,) -> G (m, act_dim)`` and ``-> h (m,)``, looped over a
            batch (simple, slow for large batches).
            ``True``: a whole batch at once, ``obs (N, obs_dim) -> G (N, m, act_dim)`` and
            ``-> h (N, m)``; ``obs`` is a numpy array or a torch tensor, the kind the
            constraint was called with, and the result may be either kind.

    A constant ``G`` or ``h`` serves every row without being copied. ``project`` runs the
    batched dual active-set method (numpy arrays and torch tensors on any device, float32 or
    float64; arithmetic in float64): the answer satisfies the KKT conditions to ``1e-9``, so it
    is the exact projection, and a feasible action comes back unchanged. A set that is empty at
    some observation raises :class:`~acgym.errors.InfeasibleConstraintError` naming it.

    Example:
        >>> c = Polyhedral(2, G=[[1.0, 1.0]], h=[0.5])
        >>> c.project(None, np.array([2.0, 2.0]))
        array([0.25, 0.25])
        >>> speed = Polyhedral(2, G=lambda s: s[:, None, :2], h=lambda s: np.ones((len(s), 1)),
        ...                    obs_dim=2, batched=True)  # w(s) . a <= 1 with w = s[:2]
    """

    name = "polyhedral"

    def __init__(self, act_dim: int, G, h, obs_dim: int | None = None, batched: bool = False):
        dynamic = callable(G) or callable(h)
        if dynamic and (not isinstance(obs_dim, (int, np.integer)) or obs_dim < 1):
            raise InvalidConstraintError(
                f"Polyhedral: G or h is a callable, so pass obs_dim (a positive int, the size "
                f"of the observation the callables read), got obs_dim={obs_dim!r}"
            )
        if not isinstance(batched, (bool, np.bool_)):
            raise InvalidConstraintError(f"Polyhedral: batched must be True or False, "
                                         f"got {batched!r}")
        super().__init__(act_dim, tuple(range(int(obs_dim))) if dynamic else ())
        self._torch_cache: dict = {}
        self.obs_dim = int(obs_dim) if dynamic else None
        self.batched = bool(batched)
        self._G = G if callable(G) else _constant_G(G, self.act_dim)
        self._h = h if callable(h) else _constant_h(h)
        if not callable(G) and not callable(h):
            if self._G.shape[0] != self._h.shape[0]:
                raise InvalidConstraintError(
                    f"Polyhedral: G has {self._G.shape[0]} rows but h has {self._h.shape[0]} "
                    f"entries; pass one bound per row of G"
                )
            self._check_nonempty(self._G, self._h)

    @property
    def dynamic(self) -> bool:
        """Whether ``G`` or ``h`` depends on the observation."""
        return callable(self._G) or callable(self._h)

    # ------------------------------------------------------------------ public API
    def project(self, obs, actions, method: str = "fast", validate: bool = True):
        """Euclidean projection of each action onto ``{a : G(s) a <= h(s), |a_i| <= 1}``.

        Args:
            obs: ``(..., obs_dim)`` observations (``None`` when ``G`` and ``h`` are constant).
            actions: ``(..., act_dim)`` actions; leading shapes broadcast with ``obs``'s.
            method: ``"fast"`` (batched dual active set) or ``"qp"`` (one reference QP per
                sample, numpy only).
            validate: check shapes and finiteness of ``obs`` and ``actions`` (``G`` and ``h``
                are always checked).

        Returns:
            ``(..., act_dim)`` projections, same type, dtype and device as ``actions``.

        Raises:
            InfeasibleConstraintError: the set is empty at some observation (named).
            InvalidConstraintError: ``G(s)`` or ``h(s)`` has the wrong shape or a NaN.
        """
        try:
            return super().project(obs, actions, method=method, validate=validate)
        except _EmptyAt as e:
            obs_shape = () if obs is None else tuple(np.shape(obs) if not B.is_torch(obs)
                                                     else obs.shape)
            act_shape = tuple(actions.shape if B.is_torch(actions) else np.shape(actions))
            lead = tuple(np.broadcast_shapes(obs_shape[:-1], act_shape[:-1]))
            where = f"row {e.row}" if len(lead) <= 1 else \
                f"index {tuple(int(i) for i in np.unravel_index(e.row, lead))}"
            raise InfeasibleConstraintError(
                f"Polyhedral: G(s) a <= h(s) has no solution in [-1, 1]^{self.act_dim} at "
                f"observation {where} of {e.total} (obs = {_show(e.obs_row)}); "
                f"{e.count} of the {e.total} observations leave no feasible action: loosen h(s) "
                "there or check G(s)"
            ) from None

    # ------------------------------------------------------------------ G(s), h(s)
    def matrices(self, obs=None, like=None):
        """``G`` and ``h`` at a batch of observations, constant ones broadcast without copies.

        Args:
            obs: ``(N, obs_dim)`` observations, or ``None`` when ``G`` and ``h`` are constant.
            like: an array or tensor whose kind and device the result takes (numpy when
                ``None``); the result is float64.

        Returns:
            ``G (NG, m, act_dim)`` and ``h (NH, m)``, with ``NG`` (``NH``) ``N`` when ``G``
            (``h``) depends on the observation and 1 when it is constant.
        """
        n_rows = 1 if obs is None else len(obs)
        like = np.empty(0) if like is None else like
        G = self._side(self._G, "G", obs, n_rows, like)
        h = self._side(self._h, "h", obs, n_rows, like)
        if G.shape[1] != h.shape[1]:
            raise InvalidConstraintError(
                f"Polyhedral: G(s) has {G.shape[1]} rows but h(s) has {h.shape[1]} entries; "
                "return one bound per row of G"
            )
        return G, h

    def _side(self, value, which: str, obs, n_rows: int, like):
        want = (n_rows, "m", self.act_dim) if which == "G" else (n_rows, "m")
        if not callable(value):
            return self._constant_as(value, which, like)
        if obs is None:
            raise InvalidConstraintError(f"Polyhedral: {which} is a callable of the "
                                         "observation; pass the observations")
        if self.batched:
            out = _as_kind(value(obs), like, which)
            if which == "G" and out.ndim == 3 and out.shape[0] == n_rows \
                    and out.shape[2] == self.act_dim:
                pass
            elif which == "h" and out.ndim == 2 and out.shape[0] == n_rows:
                pass
            else:
                raise InvalidConstraintError(
                    f"Polyhedral: batched {which}(obs) must return shape {_fmt(want)} for obs "
                    f"of shape {tuple(obs.shape)}, got {tuple(out.shape)}; return one "
                    f"{'matrix' if which == 'G' else 'vector'} per observation row, or pass "
                    "batched=False for a callable of one observation"
                )
        else:
            rows = obs.detach().cpu().numpy() if B.is_torch(obs) else np.asarray(obs)
            parts = []
            for i, row in enumerate(rows):
                part = np.asarray(value(row), dtype=np.float64)
                part = np.atleast_2d(part) if which == "G" else np.atleast_1d(part)
                ok = part.ndim == 2 and part.shape[1] == self.act_dim if which == "G" else \
                    part.ndim == 1
                if not ok or (parts and part.shape != parts[0].shape):
                    first = f", and {parts[0].shape} at row 0" if parts else ""
                    raise InvalidConstraintError(
                        f"Polyhedral: {which}(obs) must return shape {_fmt(want[1:])} with the "
                        f"same m for every observation, got {part.shape} at observation row "
                        f"{i}{first}; pad with rows 0 . a <= 1 to a common m"
                    )
                parts.append(part)
            out = _as_kind(np.stack(parts) if parts else
                           np.zeros((0, 0, self.act_dim) if which == "G" else (0, 0)),
                           like, which)
        if not B.isfinite_all(out):
            arr = out.detach().cpu().numpy() if B.is_torch(out) else out
            bad = int(np.flatnonzero(~np.isfinite(arr).reshape(len(arr), -1).all(-1))[0])
            obs_np = obs.detach().cpu().numpy() if B.is_torch(obs) else np.asarray(obs)
            raise InvalidConstraintError(
                f"Polyhedral: {which}(obs) has a NaN or inf entry at observation row {bad} "
                f"(obs = {_show(obs_np[bad])}); return finite values (a large "
                "finite bound for a side that is free)"
            )
        return out

    def _constant_as(self, value: np.ndarray, which: str, like):
        if not B.is_torch(like):
            return value[None]  # a view: (1, m, n) or (1, m)
        key = (which, like.device)
        if key not in self._torch_cache:
            import torch

            self._torch_cache[key] = torch.as_tensor(value[None], dtype=torch.float64,
                                                     device=like.device)
        return self._torch_cache[key]

    @staticmethod
    def _check_nonempty(G, h):
        import scipy.optimize

        n = G.shape[1]
        if G.shape[0] == 0:
            return
        res = scipy.optimize.linprog(np.zeros(n), A_ub=G, b_ub=h, bounds=[(-1, 1)] * n)
        if res.status == 2:
            raise InfeasibleConstraintError(
                f"Polyhedral: G a <= h has no solution in [-1, 1]^{n}; loosen h or check G"
            )

    # ------------------------------------------------------------------ Constraint hooks
    def _params(self):
        if self.dynamic:
            return {"G": "<callable>" if callable(self._G) else self._G.tolist(),
                    "h": "<callable>" if callable(self._h) else self._h.tolist(),
                    "obs_dim": self.obs_dim, "batched": self.batched}
        return {"G": self._G.tolist(), "h": self._h.tolist()}

    def __eq__(self, other):
        if type(other) is not type(self):
            return NotImplemented
        if self.dynamic or other.dynamic:  # callables compare by identity
            return (self._G is other._G or not callable(self._G)) and \
                (self._h is other._h or not callable(self._h)) and \
                self.to_dict() == other.to_dict()
        return self.to_dict() == other.to_dict()

    __hash__ = Constraint.__hash__

    def _excess(self, w, actions):
        G, h = self.matrices(w, like=actions)
        if G.shape[1] == 0:
            return actions[:, 0] * 0.0 - 1.0
        if B.is_torch(actions):
            G, h = G.to(actions.dtype), h.to(actions.dtype)
        gx = actions @ G[0].T if G.shape[0] == 1 else (G @ actions[:, :, None])[..., 0]
        return B.amax(gx - h, axis=-1)

    def _project_fast(self, w, actions):
        from acgym.constraints import _polyhedral_kernels as K

        G, h = self.matrices(w, like=actions)
        if G.shape[1] == 0 or len(actions) == 0:
            return B.clip(actions, -1.0, 1.0)
        if not _use_numba(actions):
            import torch

            from acgym.constraints._polyhedral_torch import project_torch

            x, status = project_torch(actions, G, h)
            status = status.cpu().numpy()
            if (status != K.OK).any():
                bad = np.flatnonzero(status != K.OK)
                fixed = self._resolve(w, actions, G, h, bad, status[bad])
                x[torch.as_tensor(bad, device=x.device)] = B.as_like(fixed, x)
            return x.to(actions.dtype)
        y = actions.detach().cpu().numpy() if B.is_torch(actions) else actions
        Gn = G.detach().cpu().numpy() if B.is_torch(G) else G
        hn = h.detach().cpu().numpy() if B.is_torch(h) else h
        x, status = K.project_numba(y, Gn, hn)
        if (status != K.OK).any():
            bad = np.flatnonzero(status != K.OK)
            x[bad] = self._resolve(w, y, Gn, hn, bad, status[bad])
        if B.is_torch(actions):
            import torch

            return torch.from_numpy(x).to(actions.dtype)
        return x.astype(actions.dtype, copy=False)

    def _resolve(self, w, actions, G, h, rows, status):
        """Rows the batched method did not certify: an LP confirms an empty set (and raises),
        the reference QP solves the others. Returns ``(len(rows), act_dim)`` float64."""
        import scipy.optimize

        from acgym.constraints import _polyhedral_kernels as K
        from acgym.constraints.qp import _solve_one
        from acgym.errors import ACILError

        def host(a):
            return a.detach().cpu().numpy() if B.is_torch(a) else np.asarray(a)

        G, h, y = host(G), host(h), host(actions).astype(np.float64)
        w = None if w is None else host(w)
        n = self.act_dim
        out = np.empty((len(rows), n))
        empty = []
        for j, (i, st) in enumerate(zip(rows, status)):
            Gi, hi = G[i if len(G) > 1 else 0], h[i if len(h) > 1 else 0]
            if st == K.FAILED:
                try:
                    out[j] = _solve_one(_Fixed(n, Gi, hi), None, y[i])
                    continue
                except ACILError:
                    pass
            lp = scipy.optimize.linprog(np.zeros(n), A_ub=Gi, b_ub=hi, bounds=[(-1, 1)] * n)
            if lp.status == 2:
                empty.append(i)
                continue
            try:
                out[j] = _solve_one(_Fixed(n, Gi, hi), None, y[i])
            except ACILError:
                raise ACILError(
                    f"Polyhedral: neither the batched method nor the reference QP could "
                    f"certify the projection at observation row {i} (G(s) = {Gi.tolist()}, "
                    f"h(s) = {hi.tolist()}); nearly parallel rows make it ill-conditioned: "
                    "merge or drop them"
                ) from None
        if empty:
            i = empty[0]
            raise _EmptyAt(int(i), np.zeros(0) if w is None else w[i], len(empty), len(y))
        return out

    def _qp_rows(self, w_row):
        G, h = self.matrices(None if w_row is None else np.asarray(w_row)[None])
        return 0, G[0], h[0], None


class _Fixed:
    """``G a <= h`` at one observation, in the form the reference QP reads."""

    def __init__(self, act_dim: int, G: np.ndarray, h: np.ndarray):
        self.act_dim, self._G, self._h = act_dim, G, h

    def _qp_rows(self, w_row):
        return 0, self._G, self._h, None

    def __repr__(self) -> str:
        return f"Polyhedral(act_dim={self.act_dim}) at one observation"


def _use_numba(actions) -> bool:
    """numba for numpy arrays and CPU tensors (fastest there), the torch solver elsewhere."""
    return not B.is_torch(actions) or actions.device.type == "cpu"


def _constant_G(G, act_dim: int) -> np.ndarray:
    try:
        arr = np.asarray(G, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidConstraintError(
            f"Polyhedral: G must be an (m, {act_dim}) array of numbers or a callable, got "
            f"{type(G).__name__}"
        ) from None
    if arr.ndim == 1 and arr.shape[0] == act_dim:
        arr = arr[None]  # a single row
    if arr.ndim != 2 or arr.shape[1] != act_dim:
        raise InvalidConstraintError(
            f"Polyhedral: G must have shape (m, {act_dim}), one row per inequality, got shape "
            f"{arr.shape}"
        )
    if not np.isfinite(arr).all():
        i, j = np.argwhere(~np.isfinite(arr))[0]
        raise InvalidConstraintError(
            f"Polyhedral: G has a non-finite entry G[{i}, {j}] = {arr[i, j]}; pass finite values"
        )
    return arr


def _constant_h(h) -> np.ndarray:
    try:
        arr = np.atleast_1d(np.asarray(h, dtype=np.float64))
    except (TypeError, ValueError):
        raise InvalidConstraintError(
            f"Polyhedral: h must be an (m,) vector of numbers or a callable, got "
            f"{type(h).__name__}"
        ) from None
    if arr.ndim != 1:
        raise InvalidConstraintError(f"Polyhedral: h must have shape (m,), got shape "
                                     f"{arr.shape}")
    if not np.isfinite(arr).all():
        i = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise InvalidConstraintError(
            f"Polyhedral: h has a non-finite entry h[{i}] = {arr[i]}; pass finite values (a "
            "large finite bound for a side that is free)"
        )
    return arr


def _as_kind(value, like, which: str):
    """``value`` as a float64 array of ``like``'s kind (numpy, or a tensor on its device)."""
    try:
        if B.is_torch(value):
            value = value.detach()
        if B.is_torch(like):
            import torch

            return torch.as_tensor(value, dtype=torch.float64, device=like.device)
        if B.is_torch(value):
            value = value.detach().cpu().numpy()
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, RuntimeError):
        raise InvalidConstraintError(
            f"Polyhedral: {which}(obs) must return an array of numbers, got "
            f"{type(value).__name__}"
        ) from None


def _fmt(shape) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ")"


def _show(values) -> str:
    """Observation values on one line."""
    return np.array2string(np.asarray(values), precision=6, max_line_width=10**6)
