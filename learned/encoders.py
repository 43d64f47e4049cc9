"""Input encoders shared by every policy family: text segments and observation nodes.

LID's input is a sequence of embeddings. Goal and history tokens are looked up in a token table,
normally the language model's own input embeddings (``pretrained``), so the LM reads words it
knows. The paper's ablations swap that table for a freshly initialised one per segment
(``learned`` encodings) or feed the LM a consistent nonsense string by permuting the vocabulary
(``random_string``). An observation node is its class name (mean of its token embeddings), its
state multi-hot through a linear layer and its position vector through a two-layer MLP,
concatenated and projected to the model width.
"""

from __future__ import annotations

import torch
from torch import nn

from learned.features import POSITION_DIM, Batch

SEGMENTS = ("goal", "history", "observation")


def vocabulary_permutation(vocab_size: int, seed: int, keep: tuple[int, ...] = ()) -> torch.Tensor:
    """A fixed permutation of token ids (``keep`` ids map to themselves, e.g. padding).

    Drawn from its own generator so that it depends on the seed alone, never on what else the
    process has drawn.
    """
    g = torch.Generator().manual_seed(seed)
    perm = torch.randperm(vocab_size, generator=g)
    for k in keep:
        j = int((perm == k).nonzero()[0])
        perm[j], perm[k] = perm[k].clone(), perm[j].clone()
    return perm


def masked_mean(x: torch.Tensor, mask: torch.Tensor, dim: int) -> torch.Tensor:
    """Mean of ``x`` over ``dim`` where ``mask`` is True; zeros where nothing is masked in."""
    m = mask.unsqueeze(-1).to(x.dtype)
    return (x * m).sum(dim) / m.sum(dim).clamp(min=1.0)


class NodeEncoder(nn.Module):
    """Class-name embedding, state multi-hot and position vector -> one vector per node."""

    def __init__(self, width: int, n_states: int, state_width: int, position_width: int) -> None:
        super().__init__()
        self.state = nn.Linear(n_states, state_width)
        self.position = nn.Sequential(
            nn.Linear(POSITION_DIM, position_width), nn.ReLU(),
            nn.Linear(position_width, position_width))
        self.project = nn.Linear(width + state_width + position_width, width)

    def forward(self, name_embeddings: torch.Tensor, name_mask: torch.Tensor,
                states: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
        names = masked_mean(name_embeddings, name_mask, dim=-2)  # [..., width]
        return self.project(torch.cat([names, self.state(states), self.position(positions)], -1))


class InputEncoder(nn.Module):
    """Embeds the three segments of a ``Batch``.

    ``token_table`` (the pretrained table) is passed to ``forward`` rather than owned, because the
    language model owns it: keeping one owner means one copy in the state dict and the
    fine-tuning updates reach both uses.
    """

    def __init__(self, vocab_size: int, width: int, n_states: int, *,
                 learned: tuple[str, ...] = (), random_string_seed: int | None = None,
                 state_width: int = 128, position_width: int = 128, pad_id: int = 0) -> None:
        super().__init__()
        unknown = set(learned) - set(SEGMENTS)
        if unknown:
            raise ValueError(f"unknown segments {sorted(unknown)}; expected some of {SEGMENTS}")
        self.learned_segments = tuple(s for s in SEGMENTS if s in learned)
        self.learned = nn.ModuleDict({
            s: nn.Embedding(vocab_size, width) for s in self.learned_segments})
        for table in self.learned.values():
            nn.init.normal_(table.weight, std=0.02)
        self.nodes = NodeEncoder(width, n_states, state_width, position_width)
        if random_string_seed is not None:
            perm = vocabulary_permutation(vocab_size, random_string_seed, keep=(pad_id,))
        else:
            perm = None
        # A buffer, so it is saved with the weights and moves with the model.
        self.register_buffer("permutation", perm)

    def lookup(self, segment: str, ids: torch.Tensor, token_table: nn.Embedding) -> torch.Tensor:
        if self.permutation is not None:
            ids = self.permutation[ids]
        table = self.learned[segment] if segment in self.learned else token_table
        return table(ids)

    def forward(self, batch: Batch, token_table: nn.Embedding
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        goal = self.lookup("goal", batch.goal_ids, token_table)
        history = self.lookup("history", batch.history_ids, token_table)
        return goal, history, self.encode_nodes(batch, token_table)

    def encode_nodes(self, batch: Batch, token_table: nn.Embedding) -> torch.Tensor:
        """``[B, N, width]``: each visible node's vector, 0 at padding. Computed on the visible
        nodes only (a quarter of a batch's node slots are padding, and no reader of this tensor
        looks at them)."""
        mask = batch.node_mask
        names = self.lookup("observation", batch.name_ids[mask], token_table)
        flat = self.nodes(names, batch.name_mask[mask], batch.states[mask],
                          batch.positions[mask])
        out = flat.new_zeros(mask.shape + flat.shape[-1:])
        out[mask] = flat
        return out


def pack_segments(segments: list[torch.Tensor], masks: list[torch.Tensor]
                  ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
    """Concatenate separately padded segments without gaps: ``[goal | history | nodes | pad]``.

    Each row's real positions are moved to the front in segment order, so the sequence a model
    reads has no padding in the middle (GPT-2's position ids then count real tokens only), and
    the batch is only as long as its longest row, not the sum of each segment's longest.
    Returns the packed embeddings, their mask, and for each segment the packed position of each
    of its slots (padding slots point past the end).
    """
    lengths = [m.sum(1) for m in masks]
    total = torch.stack(lengths).sum(0)
    width = int(total.max()) if total.numel() else 0
    b, d = segments[0].shape[0], segments[0].shape[-1]
    packed = segments[0].new_zeros(b, width + 1, d)  # the extra column collects padding
    offset = torch.zeros_like(total)
    positions = []
    for seg, mask, n in zip(segments, masks, lengths, strict=True):
        slot = torch.arange(seg.shape[1], device=seg.device).expand(b, -1)
        pos = torch.where(mask, offset[:, None] + slot, torch.full_like(slot, width))
        packed = packed.scatter_add(1, pos[..., None].expand(-1, -1, d), seg)
        positions.append(pos)
        offset = offset + n
    packed_mask = torch.arange(width, device=total.device)[None, :] < total[:, None]
    return packed[:, :width], packed_mask, positions


def gather_positions(hidden: torch.Tensor, positions: torch.Tensor) -> torch.Tensor:
    """``hidden[b, positions[b, i]]``, zeros for padding slots (positions past the end)."""
    padded = torch.cat([hidden, hidden.new_zeros(hidden.shape[0], 1, hidden.shape[-1])], 1)
    index = positions.clamp(max=hidden.shape[1])
    return padded.gather(1, index[..., None].expand(-1, -1, hidden.shape[-1]))
