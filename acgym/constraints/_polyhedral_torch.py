"""The dual active-set projection of ``_polyhedral_kernels`` on torch tensors, on any device.

Every row takes the same kind of step at once (select a violated constraint, take a full or a
partial step, add or drop one constraint), with masks for the rows that take the other kind or
have finished; the per-row state is the active set in ``n`` slots (indices, unit normals,
multipliers) and the pseudo-inverse ``W`` of the active normals, updated by the same rank-one
formulas as the numba kernel. Finished rows are checked against the same KKT criterion and
written out, and the batch is compacted whenever more than half of its rows have finished, so
that the few rows that need many steps do not keep the whole batch busy. Arithmetic is float64
whatever the input dtype.
"""

from __future__ import annotations

import torch

from acgym.constraints._polyhedral_kernels import (
    FAILED,
    INFEASIBLE,
    KKT_TOL,
    OK,
    ROUNDING,
    TOL_DEPENDENT,
    TOL_RATIO,
    TOL_VIOLATED,
    default_max_iter,
)


class _Rows:
    """Unit-normal constraint data shared by the rows of a batch (``NG``, ``NH`` in {1, N})."""

    def __init__(self, G: torch.Tensor, h: torch.Tensor):
        norms = G.norm(dim=-1)  # (NG, m)
        positive = norms > 0
        inv = torch.where(positive, 1.0 / torch.where(positive, norms, 1.0), 0.0)
        self.Gn = G * inv[..., None]  # (NG, m, n)
        sign = torch.where(h >= 0, 1.0, -1.0).to(h.dtype)
        # a zero row reads 0 <= h: never violated for h >= 0, always for h < 0
        self.hb = torch.where(positive, h * inv, sign)  # (max(NG, NH), m)
        self.m, self.n = G.shape[1], G.shape[2]
        self.shared_G = G.shape[0] == 1
        self.shared_h = self.hb.shape[0] == 1

    def values(self, x: torch.Tensor, ids: torch.Tensor) -> torch.Tensor:
        """Signed distances ``(R, m + 2n)`` of ``x (R, n)``, rows ``ids (R,)`` of the batch."""
        if self.shared_G:
            gx = x @ self.Gn[0].T
        else:
            gx = torch.bmm(self.Gn[ids], x[:, :, None])[..., 0]
        hb = self.hb[0] if self.shared_h else self.hb[ids]
        return torch.cat([gx - hb, x - 1.0, -x - 1.0], dim=-1)

    def normals(self, p: torch.Tensor, ids: torch.Tensor):
        """Unit normals ``(R, n)`` and bounds ``(R,)`` of constraints ``p (R,)``."""
        m, n = self.m, self.n
        general = p < m
        gi = p.clamp(max=m - 1)
        rows = self.Gn[0, gi] if self.shared_G else self.Gn[ids, gi]
        box = (p - m).clamp(min=0)
        sign = torch.where(box < n, 1.0, -1.0).to(rows.dtype)
        e = torch.nn.functional.one_hot(box % n, n).to(rows.dtype) * sign[:, None]
        hb = self.hb[0, gi] if self.shared_h else self.hb[ids, gi]
        return (torch.where(general[:, None], rows, e),
                torch.where(general, hb, torch.ones_like(hb)))


def project_torch(y: torch.Tensor, G: torch.Tensor, h: torch.Tensor,
                  max_iter: int | None = None):
    """Project each row of ``y`` onto ``{a : G a <= h, |a_i| <= 1}`` on ``y``'s device.

    Args:
        y: ``(N, n)`` points.
        G: ``(NG, m, n)`` with ``NG`` in ``{1, N}``.
        h: ``(NH, m)`` with ``NH`` in ``{1, N}``.
        max_iter: cap on active-set changes per row (default ``default_max_iter``).

    Returns:
        ``x (N, n)`` float64 projections (``y`` where the status is not ``OK``) and
        ``status (N,)`` int8 codes, as :func:`~acgym.constraints._polyhedral_kernels.project_numba`.
    """
    dev = y.device
    f64 = torch.float64
    y = y.to(f64)
    N, n = y.shape
    data = _Rows(G.to(device=dev, dtype=f64), h.to(device=dev, dtype=f64))
    M = data.m + 2 * n
    if max_iter is None:
        max_iter = default_max_iter(data.m, n)
    out = y.clone()
    status = torch.full((N,), OK, dtype=torch.int8, device=dev)

    ids = torch.arange(N, device=dev)
    yy = y
    x = y.clone()
    lam = torch.zeros(N, n, dtype=f64, device=dev)
    A = torch.zeros(N, n, n, dtype=f64, device=dev)
    W = torch.zeros(N, n, n, dtype=f64, device=dev)
    act = torch.full((N, n), -1, dtype=torch.long, device=dev)
    is_act = torch.zeros(N, M, dtype=torch.bool, device=dev)
    k = torch.zeros(N, dtype=torch.long, device=dev)
    p = torch.full((N,), -1, dtype=torch.long, device=dev)
    lamp = torch.zeros(N, dtype=f64, device=dev)
    done = torch.zeros(N, dtype=torch.bool, device=dev)
    code = torch.full((N,), OK, dtype=torch.int8, device=dev)
    slots = torch.arange(n, device=dev)
    it = 0

    def finish(mask):
        """Check the KKT criterion on the finished rows ``mask`` and write them out."""
        sel = mask & (code == OK)
        if bool(sel.any()):
            xs = x[sel].clamp(-1.0, 1.0)
            i_s = ids[sel]
            vals = data.values(xs, i_s)
            valid = slots < k[sel][:, None]
            lam_s = torch.where(valid, lam[sel], 0.0)
            res = xs - yy[sel] + (A[sel] * lam_s[..., None]).sum(1)
            tight = vals.gather(1, act[sel].clamp(min=0)).abs()
            tol = KKT_TOL * (1.0 + yy[sel].abs().amax(-1)) + ROUNDING * lam_s.abs().sum(-1)
            good = ((vals.amax(-1) <= KKT_TOL)
                    & (res.abs().amax(-1) <= tol)
                    & ~(valid & ((lam_s < -KKT_TOL) | (tight > KKT_TOL))).any(-1))
            out[i_s[good]] = xs[good]
            code[sel] = torch.where(good, OK, FAILED).to(torch.int8)
        status[ids[mask]] = code[mask]

    while True:
        need = ~done & (p < 0)
        if bool(need.any()):
            vals = data.values(x, ids).masked_fill(is_act, -torch.inf)
            best, arg = vals.max(-1)
            violated = best > TOL_VIOLATED
            done = done | (need & ~violated)
            p = torch.where(need & violated, arg, p)
            lamp = torch.where(need, 0.0, lamp)
        running = ~done
        if it >= max_iter:
            code = torch.where(running, FAILED, code).to(torch.int8)
            done = torch.ones_like(done)
            running = ~done
        n_run = int(running.sum())
        if n_run == 0:
            break
        if n_run <= len(ids) // 2 and len(ids) > 64:  # write out the finished rows, compact
            finish(done)
            keep = running
            ids, yy, x, lam, A, W = ids[keep], yy[keep], x[keep], lam[keep], A[keep], W[keep]
            act, is_act, k, p, lamp = act[keep], is_act[keep], k[keep], p[keep], lamp[keep]
            done, code = done[keep], code[keep]
            running = ~done
        it += 1

        pc = p.clamp(min=0)
        npv, bp = data.normals(pc, ids)
        r = torch.bmm(W, npv[:, :, None])[..., 0]  # unused slots of W are 0
        z = npv - torch.bmm(r[:, None, :], A)[:, 0]
        zz = (z * z).sum(-1)
        sp = (npv * x).sum(-1) - bp
        independent = zz > TOL_DEPENDENT * TOL_DEPENDENT
        t2 = torch.where(independent, sp / torch.where(independent, zz, 1.0), torch.inf)
        valid = slots < k[:, None]
        pos = valid & (r > TOL_RATIO)
        ratios = torch.where(pos, lam / torch.where(pos, r, 1.0), torch.inf)
        t1, drop = ratios.min(-1)
        infeasible = running & ~independent & ~pos.any(-1)
        code = torch.where(infeasible, INFEASIBLE, code).to(torch.int8)
        done = done | infeasible
        step = running & ~infeasible
        full = step & (t2 <= t1)
        part = step & ~full
        t = torch.where(full, t2, torch.where(part, t1, 0.0))
        x = x - torch.where(independent, t, 0.0)[:, None] * z
        lam = lam - t[:, None] * r
        lamp = lamp + t

        if bool(full.any()):
            b = z / torch.where(full, zz, 1.0)[:, None]
            W = torch.where(full[:, None, None], W - r[:, :, None] * b[:, None, :], W)
            f = full.nonzero()[:, 0]
            kf, pf = k[f], p[f]
            W[f, kf] = b[f]
            A[f, kf] = npv[f]
            lam[f, kf] = lamp[f]
            act[f, kf] = pf
            is_act[f, pf] = True
            k[f] = kf + 1
            p[f] = -1
        if bool(part.any()):
            d = part.nonzero()[:, 0]
            ld = drop[d]
            Wd = W[d]
            wl = Wd[torch.arange(len(d), device=dev), ld]  # (D, n)
            g = torch.bmm(Wd, wl[:, :, None])[..., 0] / (wl * wl).sum(-1, keepdim=True)
            Wd = Wd - g[:, :, None] * wl[:, None, :]
            W[d] = Wd
            is_act[d, act[d, ld]] = False
            last = k[d] - 1
            W[d, ld] = W[d, last]
            A[d, ld] = A[d, last]
            lam[d, ld] = lam[d, last]
            act[d, ld] = act[d, last]
            W[d, last] = 0.0
            A[d, last] = 0.0
            lam[d, last] = 0.0
            act[d, last] = -1
            k[d] = last
    finish(done)
    return out, status
