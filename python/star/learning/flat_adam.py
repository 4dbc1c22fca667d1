"""Adam over parameters packed into one flat buffer per group (PPO's optimiser).

A PPO minibatch of a K = 22 actor is small, so on the CPU an optimiser step costs
what its tensor operations cost to launch, not what they compute: torch.optim.Adam
issues about six operations per parameter (its foreach path loops over the
parameters on the CPU), and clip_grad_norm_ two more. FlatAdam moves each group's
parameters and gradients into one flat tensor (every parameter becomes a view of it)
and runs the same arithmetic as torch.optim.Adam(foreach=True) once per group. Adam is
elementwise, so the numbers are the same bit for bit (tests/test_flat_adam.py pins
both, step by step, against torch). Its state_dict has torch.optim.Adam's layout, so
checkpoints written by either load into the other.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, cast

import torch
from torch import nn


class FlatAdam:
    """Adam (no weight decay, amsgrad or maximize) on flat per-group buffers.

    groups: dicts with "params" (parameters, each in one group only) and "lr"; other
    keys are kept (star.learning.ppo's "scale"). Gradients are views of one zeroed
    buffer per group, so autograd accumulates into them in place: call zero_grad()
    before each backward, as with torch's optimisers.
    """

    def __init__(
        self,
        groups: Sequence[dict[str, Any]],
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.betas, self.eps = (float(betas[0]), float(betas[1])), float(eps)
        self.param_groups: list[dict[str, Any]] = []
        self._flat: list[tuple[torch.Tensor, torch.Tensor]] = []  # (data, grad) per group
        self._moments: list[tuple[torch.Tensor, torch.Tensor]] = []  # (exp_avg, exp_avg_sq)
        self._grad_at: list[list[int]] = []  # where each parameter's .grad view starts
        self.steps = 0
        seen: set[int] = set()
        for g in groups:
            params = list(g["params"])
            if not params or any(id(p) in seen for p in params):
                raise ValueError("every group needs parameters, and each parameter one group")
            seen.update(id(p) for p in params)
            self.param_groups.append({**g, "params": params, "lr": float(g["lr"])})
            self._flat.append(_pack(params))
            self._grad_at.append([cast(torch.Tensor, p.grad).data_ptr() for p in params])
            data = self._flat[-1][0]
            self._moments.append((torch.zeros_like(data), torch.zeros_like(data)))

    def zero_grad(self) -> None:
        for _, grad in self._flat:
            grad.zero_()

    def clip_grad_norm_(self, params: Sequence[nn.Parameter], max_norm: float) -> torch.Tensor:
        """torch.nn.utils.clip_grad_norm_(params, max_norm), one multiply per group.

        The total norm is computed as torch computes it on the CPU (one norm per
        parameter, in the order of `params`, which fixes its rounding, then the norm of
        those); params must be this optimiser's."""
        norms = [torch.linalg.vector_norm(p.grad) for p in params if p.grad is not None]
        total = torch.linalg.vector_norm(torch.stack(norms))
        coef = torch.clamp(max_norm / (total + 1e-6), max=1.0)
        for _, grad in self._flat:
            grad.mul_(coef)
        return total

    def step(self) -> None:
        """One Adam step: torch's _multi_tensor_adam, operation for operation."""
        for g, at in zip(self.param_groups, self._grad_at, strict=True):
            # a .grad set anew (Module.zero_grad() sets None) would escape the buffer
            # and this step would silently use zeros
            for p, ptr in zip(g["params"], at, strict=True):
                if p.grad is None or p.grad.data_ptr() != ptr:
                    raise RuntimeError(
                        "a parameter's .grad was replaced after FlatAdam packed it (did "
                        "Module.zero_grad() set it to None?); call FlatAdam.zero_grad() only"
                    )
        self.steps += 1
        beta1, beta2 = self.betas
        bias1, bias2 = 1 - beta1**self.steps, 1 - beta2**self.steps
        with torch.no_grad():
            for g, (data, grad), (exp_avg, exp_avg_sq) in zip(
                self.param_groups, self._flat, self._moments, strict=True
            ):
                exp_avg.lerp_(grad, 1 - beta1)
                exp_avg_sq.mul_(beta2)
                exp_avg_sq.addcmul_(grad, grad, value=1 - beta2)
                denom = exp_avg_sq.sqrt()
                denom.div_(bias2**0.5)
                denom.add_(self.eps)
                data.addcdiv_(exp_avg, denom, value=(g["lr"] / bias1) * -1)

    def repack(self) -> None:
        """Make every parameter a view of this optimiser's buffers again, keeping the
        values it has now (after a RowAdam trained it as one of its rows)."""
        with torch.no_grad():
            for g, (data, grad) in zip(self.param_groups, self._flat, strict=True):
                views = zip(_views(g["params"], data), _views(g["params"], grad), strict=True)
                for p, (d, gv) in zip(g["params"], views, strict=True):
                    d.copy_(p.data)
                    p.data, p.grad = d, gv

    def state_dict(self) -> dict[str, Any]:
        """torch.optim.Adam's state_dict layout (parameters numbered across groups)."""
        state: dict[int, dict[str, torch.Tensor]] = {}
        groups, i = [], 0
        for g, (exp_avg, exp_avg_sq) in zip(self.param_groups, self._moments, strict=True):
            ids = []
            for m, v in zip(_views(g["params"], exp_avg), _views(g["params"], exp_avg_sq),
                            strict=True):  # fmt: skip
                if self.steps:
                    step = torch.tensor(float(self.steps))
                    state[i] = {"step": step, "exp_avg": m.clone(), "exp_avg_sq": v.clone()}
                ids.append(i)
                i += 1
            hyper = {k: v for k, v in g.items() if k != "params"}
            groups.append({**_TORCH_KEYS, **hyper, "betas": self.betas, "eps": self.eps,
                           "params": ids})  # fmt: skip
        return {"state": state, "param_groups": groups}

    def load_state_dict(self, sd: dict[str, Any]) -> None:
        """Load a FlatAdam or torch.optim.Adam state_dict of the same parameter shapes."""
        saved = sd["param_groups"]
        if len(saved) != len(self.param_groups) or any(
            len(s["params"]) != len(g["params"])
            for s, g in zip(saved, self.param_groups, strict=True)
        ):
            raise ValueError("optimiser state of other parameter groups")
        for s in saved:
            other = {k: s.get(k, v) for k, v in _SAME.items()}
            other.update(betas=tuple(s.get("betas", self.betas)), eps=s.get("eps", self.eps))
            if other != {**_SAME, "betas": self.betas, "eps": self.eps}:
                raise ValueError(f"optimiser state of another Adam variant: {other}")
        steps = {float(st["step"]) for st in sd["state"].values()}
        if len(steps) > 1:
            raise ValueError(f"optimiser state with unequal step counts {sorted(steps)}")
        for s, g, (exp_avg, exp_avg_sq) in zip(saved, self.param_groups, self._moments,
                                               strict=True):  # fmt: skip
            for i, m, v in zip(s["params"], _views(g["params"], exp_avg),
                               _views(g["params"], exp_avg_sq), strict=True):  # fmt: skip
                st = sd["state"].get(i)
                if st and not st["exp_avg"].shape == st["exp_avg_sq"].shape == m.shape:
                    raise ValueError(
                        f"optimiser state for a parameter of shape {tuple(st['exp_avg'].shape)}"
                        f", not {tuple(m.shape)}"
                    )
                m.copy_(st["exp_avg"] if st else torch.zeros_like(m))
                v.copy_(st["exp_avg_sq"] if st else torch.zeros_like(v))
            g.update({k: v for k, v in s.items() if k not in ("params", "betas", "eps")})
        self.steps = int(steps.pop()) if steps else 0


# torch.optim.Adam options FlatAdam implements only at these values
_SAME: dict[str, Any] = {"weight_decay": 0, "amsgrad": False, "maximize": False}
# the other keys torch.optim.Adam.load_state_dict expects in a group
_TORCH_KEYS = {**_SAME, "foreach": True, "capturable": False, "differentiable": False}
_TORCH_KEYS["fused"] = None


def _pack(params: list[nn.Parameter]) -> tuple[torch.Tensor, torch.Tensor]:
    """One flat data and one zeroed gradient buffer; each parameter becomes a view of
    both (its values unchanged)."""
    with torch.no_grad():
        data = torch.cat([p.detach().reshape(-1) for p in params])
    grad = torch.zeros_like(data)
    for p, d, gv in zip(params, _views(params, data), _views(params, grad), strict=True):
        p.data = d
        p.grad = gv
    return data, grad


def _views(params: Sequence[torch.Tensor], flat: torch.Tensor) -> list[torch.Tensor]:
    """flat cut into one view per parameter, in order, each of its shape."""
    out, o = [], 0
    for p in params:
        n = p.numel()
        out.append(flat[o : o + n].view(p.shape))
        o += n
    return out


class RowAdam:
    """Adam for `rows` independent copies of one parameter set, stacked on a leading axis
    (star.learning.ppo.batched trains many partitions' actors at once).

    Every parameter is (rows, ...), packed as in FlatAdam into one flat buffer per group
    (each parameter a contiguous view of it), and a row is one copy: its own learning
    rate (group "lr" is a (rows,) float64 tensor), its own step count (copies resumed
    at different iterations) and its own gradient-norm clip. Per row the arithmetic is
    torch.optim.Adam's; the gradient norm is the row's Euclidean norm in one sum, not
    torch's norm of per-parameter norms, so a row equals FlatAdam within float
    rounding, not bit for bit.
    """

    def __init__(
        self,
        groups: Sequence[dict[str, Any]],
        rows: int,
        betas: tuple[float, float] = (0.9, 0.999),
        eps: float = 1e-8,
    ) -> None:
        self.rows, self.betas, self.eps = int(rows), (float(betas[0]), float(betas[1])), float(eps)
        self.param_groups: list[dict[str, Any]] = []
        self._flat: list[tuple[torch.Tensor, torch.Tensor]] = []
        self._moments: list[tuple[torch.Tensor, torch.Tensor]] = []
        self._row_of: list[torch.Tensor] = []  # each buffer element's row
        self.steps = torch.zeros(self.rows, dtype=torch.float64)
        for g in groups:
            params = list(g["params"])
            if not params or any(p.dim() < 1 or p.shape[0] != self.rows for p in params):
                raise ValueError(f"every group needs parameters of {self.rows} rows")
            lr = torch.as_tensor(g["lr"], dtype=torch.float64).expand(self.rows).clone()
            self.param_groups.append({**g, "params": params, "lr": lr})
            self._flat.append(_pack(params))
            rows_ = [torch.arange(self.rows).repeat_interleave(p[0].numel()) for p in params]
            self._row_of.append(torch.cat(rows_))
            data = self._flat[-1][0]
            self._moments.append((torch.zeros_like(data), torch.zeros_like(data)))

    def zero_grad(self) -> None:
        for _, grad in self._flat:
            grad.zero_()

    def clip_grad_norm_(self, max_norm: float) -> torch.Tensor:
        """Each row's gradients scaled to a total norm of at most max_norm; the (rows,)
        norms before."""
        sq = torch.zeros(self.rows)
        for (_, grad), row_of in zip(self._flat, self._row_of, strict=True):
            sq.index_add_(0, row_of, grad * grad)
        total = sq.sqrt()
        coef = torch.clamp(max_norm / (total + 1e-6), max=1.0)
        for (_, grad), row_of in zip(self._flat, self._row_of, strict=True):
            grad.mul_(coef[row_of])
        return total

    def step(self) -> None:
        """One Adam step of every row, each at its own learning rate and step count."""
        beta1, beta2 = self.betas
        self.steps += 1
        bias1 = 1 - beta1**self.steps  # float64, as torch's Python-float bias terms
        bias2_sqrt = (1 - beta2**self.steps).sqrt().float()
        with torch.no_grad():
            for g, (data, grad), (exp_avg, exp_avg_sq), row_of in zip(
                self.param_groups, self._flat, self._moments, self._row_of, strict=True
            ):
                exp_avg.lerp_(grad, 1 - beta1)
                exp_avg_sq.mul_(beta2).addcmul_(grad, grad, value=1 - beta2)
                denom = (exp_avg_sq.sqrt() / bias2_sqrt[row_of]).add_(self.eps)
                rate = (g["lr"] / bias1).float()[row_of]
                data.addcdiv_(exp_avg * rate, denom, value=-1.0)

    def _row(self, g: dict[str, Any], flat: torch.Tensor, r: int) -> list[torch.Tensor]:
        """Row r of one group's buffer: a view per parameter, of one copy's shape."""
        return [v[r] for v in _views(g["params"], flat)]

    def row_state_dict(self, r: int) -> dict[str, Any]:
        """Row r as torch.optim.Adam's state_dict of one copy's parameters (FlatAdam and
        torch load it)."""
        state: dict[int, dict[str, torch.Tensor]] = {}
        groups, i = [], 0
        for g, (exp_avg, exp_avg_sq) in zip(self.param_groups, self._moments, strict=True):
            ids = []
            for m, v in zip(self._row(g, exp_avg, r), self._row(g, exp_avg_sq, r), strict=True):
                if self.steps[r] > 0:
                    step = torch.tensor(float(self.steps[r]))
                    state[i] = {"step": step, "exp_avg": m.clone(), "exp_avg_sq": v.clone()}
                ids.append(i)
                i += 1
            hyper = {k: v for k, v in g.items() if k not in ("params", "lr")}
            groups.append({**_TORCH_KEYS, **hyper, "lr": float(g["lr"][r]),
                           "betas": self.betas, "eps": self.eps, "params": ids})  # fmt: skip
        return {"state": state, "param_groups": groups}

    def load_row_state_dict(self, r: int, sd: dict[str, Any]) -> None:
        """Row r from one copy's optimiser state (FlatAdam's or torch's state_dict)."""
        saved = sd["param_groups"]
        if len(saved) != len(self.param_groups):
            raise ValueError("optimiser state of other parameter groups")
        steps = {float(st["step"]) for st in sd["state"].values()}
        if len(steps) > 1:
            raise ValueError(f"optimiser state with unequal step counts {sorted(steps)}")
        self.steps[r] = steps.pop() if steps else 0.0
        for s, g, (exp_avg, exp_avg_sq) in zip(saved, self.param_groups, self._moments,
                                               strict=True):  # fmt: skip
            ms, vs = self._row(g, exp_avg, r), self._row(g, exp_avg_sq, r)
            for i, m, v in zip(s["params"], ms, vs, strict=True):
                st = sd["state"].get(i)
                m.copy_(st["exp_avg"] if st else torch.zeros_like(m))
                v.copy_(st["exp_avg_sq"] if st else torch.zeros_like(v))
            g["lr"][r] = float(s["lr"])
