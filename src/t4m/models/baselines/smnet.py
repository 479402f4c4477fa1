"""SMNet's two-stage pipeline (the paper's Fig. 2 (c)) as a model: a Trans4Map whose egocentric encoder is
frozen, so that its features can be computed once ahead of training and stored
(:mod:`t4m.training.offline`)."""

from __future__ import annotations

from torch import nn

from t4m.geometry import MapProjector
from t4m.models.trans4map import Trans4Map

__all__ = ["SMNet"]


class SMNet(Trans4Map):
    """A :class:`~t4m.models.trans4map.Trans4Map` whose encoder never trains: no gradients, and eval mode
    (batch-norm statistics too) whatever mode the rest is in. Stored features go through
    :meth:`~t4m.models.trans4map.Trans4Map.map_features`; frames through :meth:`forward`, which gives the
    same features.

    Args:
        encoder, memory, decoder, projector: as :class:`~t4m.models.trans4map.Trans4Map` (SMNet: a RedNet
            encoder, RGB-D, and one forward GRU memory).
    """

    def __init__(
        self, encoder: nn.Module, memory: nn.Module, decoder: nn.Module, projector: MapProjector
    ) -> None:
        super().__init__(encoder=encoder, memory=memory, decoder=decoder, projector=projector)
        self.encoder.requires_grad_(False)
        self.encoder.eval()

    def train(self, mode: bool = True) -> SMNet:
        """As ``nn.Module.train``, but the frozen encoder stays in eval mode."""
        super().train(mode)
        self.encoder.eval()
        return self
