"""A faster tanh for the policies' networks on the CPU.

torch's CPU ``tanh`` (2.13, float32) rounds to within about half an ulp, and pays for it: on
this project's 2-core AMD EPYC host it took 0.9 to 1.1 ms for a 4096 x 64 batch, 12 to 15
times NumPy's ``np.tanh`` (1.4 ulp) and longer than the matrix product before it. In the
shipped PPO set-up (two 64-unit tanh layers in the actor and in the critic, minibatches of
4096 and rollout batches of 256) the forward tanh was about a quarter of the learner's time
(``torch.profiler``: 27 % of ``train()``'s self time, above ``mm``) and about half of the
policy's forward pass in the rollout (256 rows, timed alone: 485 to 519 us with torch's tanh,
176 to 291 us with NumPy's).

:class:`FastTanh` is ``nn.Tanh`` with its forward pass computed by ``np.tanh`` for CPU
float32 and float64 tensors (and by ``torch.tanh`` for anything else), and its backward pass
torch's own ``tanh_backward`` on the output, ``grad * (1 - y^2)``, as ``nn.Tanh``'s.
:func:`use_fast_tanh` swaps it in for every ``nn.Tanh`` of a module in place; the module's
parameters, its ``state_dict`` and what SB3 saves of it stay as they were, so a model trained
this way saves as plain SB3 and loads (with ``nn.Tanh``) anywhere. The function is the same
to 1.4 ulp (``tests/training/test_activations.py`` holds it to 4 ulp of the exact tanh and
2e-7 of torch's for magnitudes from 1e-40 to 100, and its gradients to torch's); the
training script swaps it in unless the config's ``fast_tanh`` is false (training/README.md
gives the measured difference).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th

_FAST_DTYPES = (th.float32, th.float64)


def _numpy_tanh(x: th.Tensor) -> th.Tensor:
    a = x.detach().numpy()
    out = np.empty(a.shape, a.dtype)   # an array for a 0-d input too
    np.tanh(a, out=out)
    return th.from_numpy(out)


class _NumpyTanh(th.autograd.Function):
    """tanh with the forward pass in NumPy; backward ``grad * (1 - y^2)`` from the output.
    (The older form with ``ctx`` in ``forward``: torch 2.13 inspects the signature of a
    ``setup_context`` form at every call, 20 us, more than the tanh of 256 x 64 values.)"""

    @staticmethod
    def forward(ctx: Any, x: th.Tensor) -> th.Tensor:
        y = _numpy_tanh(x)
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx: Any, grad: th.Tensor) -> th.Tensor:
        (y,) = ctx.saved_tensors
        return th.ops.aten.tanh_backward(grad, y)


def fast_tanh(x: th.Tensor) -> th.Tensor:
    """``tanh(x)``: NumPy's for a CPU float32 or float64 tensor (gradients as torch's),
    ``torch.tanh`` for any other."""
    if x.device.type != "cpu" or x.dtype not in _FAST_DTYPES or x.layout != th.strided:
        return th.tanh(x)
    if x.requires_grad and th.is_grad_enabled():
        return _NumpyTanh.apply(x)
    return _numpy_tanh(x)   # the rollout's pass: no graph to record


class FastTanh(th.nn.Tanh):
    """``nn.Tanh`` computed by :func:`fast_tanh`."""

    def forward(self, input: th.Tensor) -> th.Tensor:  # noqa: A002 (nn.Tanh's name)
        return fast_tanh(input)


def use_fast_tanh(module: th.nn.Module) -> int:
    """Replace every ``nn.Tanh`` (exactly that class) under ``module`` by :class:`FastTanh`,
    in place; returns how many were replaced."""
    found = [(parent, name) for parent in module.modules()
             for name, child in parent.named_children() if type(child) is th.nn.Tanh]
    for parent, name in found:
        setattr(parent, name, FastTanh())
    return len(found)
