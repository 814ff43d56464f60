"""Gradient clipping + AdamW + EMA of one model on flat buffers, bit-identical to the
per-tensor path.

The per-tensor path (``clip_grad_norm_``, ``torch.optim.AdamW.step`` -- on CPU its
single-tensor implementation -- and :meth:`ectlab.training.train.EMA.update`) issues about
ten tensor operations per parameter tensor: about 800 small operations per update for the
default policy's 66 tensors, which cost more in dispatch than in arithmetic.
:class:`FlatUpdate` keeps the optimiser's moments, step counts and the EMA shadow of every
parameter in one flat buffer per quantity (the optimiser's and the EMA's state entries
become views into them, so ``state_dict`` / ``load_state_dict`` and checkpoints are
unchanged) and runs the same element-wise operations, with the same scalars, once per
parameter group on the whole buffer:

* clipping: the same per-tensor norms (``_foreach_norm``, in model parameter order, as
  ``clip_grad_norm_`` takes them), the same total and factor, applied to the
  concatenated gradients ``G``;
* AdamW: ``step += 1``, ``P *= 1 - lr wd``, ``M.lerp_(G, 1 - b1)``,
  ``V.mul_(b2).addcmul_(G, G, 1 - b2)``, ``P.addcdiv_(M, sqrt(V) / bc2 ** 0.5 + eps,
  -lr / bc1)`` with the bias corrections computed from the same Python floats;
* EMA: ``S.mul_(d).add_(P, alpha=1 - d)``, buffers copied.

Every operation is element-wise, so each element sees exactly the arithmetic it sees per
tensor (ATen's vectorised and scalar-tail loops agree on this CPU for these ops, checked
by ``tests/test_training.py::test_fast_update_is_bit_identical_to_b70cc45``); only the
norms are reductions, and they stay per tensor.  The parameters themselves stay separate
tensors: a flat master copy ``P`` is updated and copied back (and re-read when a
parameter was changed in place outside, e.g. by ``load_state_dict``).  After an update
``p.grad`` holds the unclipped gradient (the per-tensor path clips it in place).

Used by :func:`ectlab.training.train.train_step` on CPU models trained with
:func:`~ectlab.training.train.make_optimizer`'s AdamW; anything else (CUDA, a parameter
without gradient, amsgrad, tensor learning rates, ...) takes the per-tensor path, and an
engine whose state was replaced or bypassed is rebuilt from the current state.
"""
from __future__ import annotations

import numbers

import torch
from torch import nn

_FLAGS_OFF = ("amsgrad", "maximize", "capturable", "differentiable")


def _is_number(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _scalar_dtype() -> torch.dtype:
    return torch.float64 if torch.get_default_dtype() == torch.float64 else torch.float32


class FlatUpdate:
    """Clip + AdamW + EMA for ``policy`` / ``optimizer`` / ``ema`` (see module docstring).

    Build with :meth:`build` (None when the combination is not supported); before each
    update check :meth:`matches` (False after e.g. ``optimizer.load_state_dict``, which
    replaces the state tensors: build again, which adopts the loaded values)."""

    def __init__(self, policy: nn.Module, optimizer: torch.optim.Optimizer, ema) -> None:
        self.policy, self.optimizer, self.ema = policy, optimizer, ema
        self.model_params = list(policy.parameters())
        self.params = [p for g in optimizer.param_groups for p in g["params"]]
        n = sum(p.numel() for p in self.params)
        like = self.params[0]
        self.P = torch.empty(n, dtype=like.dtype, device=like.device)
        self.G = torch.empty_like(self.P)
        self.M = torch.zeros_like(self.P)
        self.V = torch.zeros_like(self.P)
        self.D = torch.empty_like(self.P)
        self.S = torch.empty_like(self.P) if ema is not None else None
        state = optimizer.state
        steps = [state[p]["step"] for p in self.params if state.get(p)]
        step0 = steps[0] if steps else torch.tensor(0.0, dtype=_scalar_dtype())
        self.steps = torch.full((len(self.params),), float(step0), dtype=step0.dtype, device=step0.device)
        names = {id(p): k for k, p in policy.named_parameters()}
        self.groups = []            # (param group, flat slice, its params, their views of P)
        self.p_views, self.m_views, self.v_views, self.s_views, self.step_views = [], [], [], [], []
        off = 0
        for group in optimizer.param_groups:
            lo = off
            pv = []
            for p in group["params"]:
                k = p.numel()
                views = [buf[off:off + k].view_as(p) for buf in (self.P, self.M, self.V)]
                views[0].copy_(p.detach())
                st = state.get(p)
                if st:                                   # adopt existing (e.g. loaded) moments
                    views[1].copy_(st["exp_avg"])
                    views[2].copy_(st["exp_avg_sq"])
                self.p_views.append(views[0])
                self.m_views.append(views[1])
                self.v_views.append(views[2])
                pv.append(views[0])
                if ema is not None:
                    sv = self.S[off:off + k].view_as(p)
                    sv.copy_(ema.shadow[names[id(p)]])
                    self.s_views.append(sv)
                off += k
            self.groups.append((group, slice(lo, off), list(group["params"]), pv))
        for i, p in enumerate(self.params):           # the optimiser's / EMA's entries become views
            sv = self.steps[i]
            self.step_views.append(sv)
            state[p] = {"step": sv, "exp_avg": self.m_views[i], "exp_avg_sq": self.v_views[i]}
            if ema is not None:
                ema.shadow[names[id(p)]] = self.s_views[i]
        self._state = state
        self.names = [names[id(p)] for p in self.params]
        if ema is not None:       # buffers (normalisation statistics) are copied, as EMA.update does
            self.buffer_names = [k for k in ema.shadow if k not in ema.param_names]
        self._versions = [p._version for p in self.params]

    # ------------------------------------------------------------------ eligibility
    @staticmethod
    def supported(policy: nn.Module, optimizer: torch.optim.Optimizer, ema) -> bool:
        """True when ``optimizer`` is a plain CPU AdamW over exactly ``policy``'s float32
        parameters, every parameter has a dense gradient and the state is uniform."""
        if type(optimizer) is not torch.optim.AdamW:
            return False
        params = [p for g in optimizer.param_groups for p in g["params"]]
        model = list(policy.parameters())
        if len(params) != len(model) or {id(p) for p in params} != {id(p) for p in model} or not params:
            return False
        for g in optimizer.param_groups:
            if any(g.get(f) for f in _FLAGS_OFF) or g.get("foreach") or g.get("fused"):
                return False
            if not g.get("decoupled_weight_decay", True):
                return False
            if not all(_is_number(g[k]) for k in ("lr", "weight_decay", "eps")) or not all(map(_is_number, g["betas"])):
                return False
        dtype = params[0].dtype
        for p in params:
            if p.device.type != "cpu" or p.dtype != dtype or dtype not in (torch.float32, torch.float64):
                return False
            if p.grad is None or p.grad.is_sparse or p.grad.shape != p.shape or p.grad.dtype != dtype:
                return False
        states = [optimizer.state.get(p) for p in params]
        if any(states) and not all(states):
            return False
        if all(states):
            steps = [s["step"] for s in states]
            if any(not isinstance(t, torch.Tensor) or t.numel() != 1 or t.device.type != "cpu" for t in steps):
                return False
            if len({float(t) for t in steps}) != 1 or len({t.dtype for t in steps}) != 1:
                return False
            if any(set(s) != {"step", "exp_avg", "exp_avg_sq"} for s in states):
                return False
        if ema is not None:
            names = [k for k, _ in policy.named_parameters()]
            if set(names) != set(ema.param_names) or any(ema.shadow[k].shape != p.shape
                                                          for k, p in policy.named_parameters()):
                return False
        return True

    @classmethod
    def build(cls, policy: nn.Module, optimizer: torch.optim.Optimizer, ema) -> "FlatUpdate | None":
        return cls(policy, optimizer, ema) if cls.supported(policy, optimizer, ema) else None

    def matches(self, policy: nn.Module, optimizer: torch.optim.Optimizer, ema) -> bool:
        """Whether this engine still owns the state of exactly these objects and every
        parameter has a gradient (checked before each update; cheap identity checks)."""
        if policy is not self.policy or optimizer is not self.optimizer or ema is not self.ema:
            return False
        if optimizer.state is not self._state:
            return False
        cur = [p for g in optimizer.param_groups for p in g["params"]]
        if len(cur) != len(self.params) or any(a is not b for a, b in zip(cur, self.params)):
            return False
        st = self._state
        for i, p in enumerate(self.params):
            s = st.get(p)
            if (s is None or p.grad is None or s.get("exp_avg") is not self.m_views[i]
                    or s.get("exp_avg_sq") is not self.v_views[i] or s.get("step") is not self.step_views[i]):
                return False
        if ema is not None and any(ema.shadow.get(k) is not v for k, v in zip(self.names, self.s_views)):
            return False
        return all(not any(g.get(f) for f in _FLAGS_OFF) and _is_number(g["lr"]) for g, *_ in self.groups)

    # ------------------------------------------------------------------ update
    @torch.no_grad()
    def step(self, grad_clip: float, ema_step: int) -> torch.Tensor:
        """One update; returns the pre-clipping global gradient norm (0-dim tensor)."""
        if any(p._version != v for p, v in zip(self.params, self._versions)):
            torch._foreach_copy_(self.p_views, [p.detach() for p in self.params])   # changed outside
        grads = [p.grad for p in self.model_params]
        if grad_clip > 0:          # torch.nn.utils.clip_grad_norm_ (per-tensor norms in model order)
            total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads, 2.0)), 2.0)
            coef = torch.clamp(float(grad_clip) / (total + 1e-6), max=1.0)
        else:                      # the per-tensor path's norm without clipping
            total = torch.linalg.vector_norm(torch.stack([g.detach().norm() for g in grads]))
            coef = None
        self.steps.add_(1)
        step = self.steps[0].item()
        for group, sl, params, pviews in self.groups:
            if not params:
                continue
            G, P, M, V, D = self.G[sl], self.P[sl], self.M[sl], self.V[sl], self.D[sl]
            torch.cat([p.grad.reshape(-1) for p in params], out=G)
            if coef is not None:
                G.mul_(coef)
            lr, wd, eps = group["lr"], group["weight_decay"], group["eps"]
            beta1, beta2 = group["betas"]
            if wd != 0:
                P.mul_(1 - lr * wd)
            M.lerp_(G, 1 - beta1)
            V.mul_(beta2).addcmul_(G, G, value=1 - beta2)
            bias_correction1 = 1 - beta1 ** step
            bias_correction2 = 1 - beta2 ** step
            step_size = lr / bias_correction1
            bias_correction2_sqrt = bias_correction2 ** 0.5
            torch.sqrt(V, out=D)
            D.div_(bias_correction2_sqrt).add_(eps)
            P.addcdiv_(M, D, value=-step_size)
        torch._foreach_copy_(self.params, self.p_views)
        self._versions = [p._version for p in self.params]
        self.optimizer._opt_called = True          # what torch's step wrapper records for the LR scheduler
        if self.ema is not None:
            d = min(self.ema.decay, (1.0 + ema_step) / (10.0 + ema_step))
            self.S.mul_(d).add_(self.P, alpha=1.0 - d)
            for k in self.buffer_names:
                self.ema.shadow[k].copy_(self.policy.get_buffer(k))
        return total
