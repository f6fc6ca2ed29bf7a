"""An exponential moving average of a network's weights during training.

After every optimiser step each floating tensor of the state dict (parameters and
buffers) moves a fraction ``1 - decay`` of the way towards the network's current
value::

    ema <- decay * ema + (1 - decay) * weights

Integer tensors (counters such as BatchNorm's ``num_batches_tracked``) are copied. The
average starts at the weights the run starts from, so in a fine-tuning run it begins
at the parent checkpoint and drifts towards the new optimum over about
``1 / (1 - decay)`` steps: a smoothed path that averages out the step-to-step noise of
fine-tuning, like the mean of checkpoints of ``train/average.py`` but without storing
them. The average is kept in float32 whatever the training precision.
"""

from __future__ import annotations

import copy

import torch
from torch import Tensor, nn

__all__ = ["WeightEMA"]


class WeightEMA:
    """The moving average of ``model``'s state dict (see the module docstring).

    Args:
        model: the network being trained (not DDP-wrapped); its current weights start
            the average.
        decay: in ``[0, 1)``; 0 makes the average equal the latest weights.
    """

    def __init__(self, model: nn.Module, decay: float) -> None:
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"WeightEMA: decay must be in [0, 1), got {decay}")
        self.decay = float(decay)
        self.state: dict[str, Tensor] = {
            k: v.detach().clone().float() if v.is_floating_point() else v.detach().clone()
            for k, v in model.state_dict().items()
        }

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        """Move the average towards ``model``'s current weights by ``1 - decay``."""
        current = model.state_dict()
        if current.keys() != self.state.keys():
            raise ValueError("WeightEMA.update: the model's tensors differ from the averaged ones")
        for k, avg in self.state.items():
            v = current[k].detach()
            if avg.is_floating_point():
                avg.lerp_(v.to(avg.device, torch.float32), 1.0 - self.decay)
            else:
                avg.copy_(v)

    def state_dict(self) -> dict[str, Tensor]:
        """The averaged tensors (the live ones; copy before changing them)."""
        return self.state

    def load_state_dict(self, state: dict[str, Tensor]) -> None:
        """Restore an average saved with :meth:`state_dict` (a resumed run)."""
        if state.keys() != self.state.keys():
            raise ValueError("WeightEMA.load_state_dict: the saved tensors differ from the model's")
        for k, v in state.items():
            self.state[k].copy_(v)

    def averaged_model(self, model: nn.Module) -> nn.Module:
        """A copy of ``model`` holding the averaged weights (``model`` is left as it is)."""
        out = copy.deepcopy(model)
        out.load_state_dict(self.state)
        return out
