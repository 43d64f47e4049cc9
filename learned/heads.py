"""Action heads shared by every policy family: a verb, then its objects, chosen among visible nodes.

The action distribution factorises as ``p(verb) p(obj1 | verb) p(obj2 | verb, obj1)``. Objects are
scored by attention: a query from the context vector (plus the verb, plus the first object) against
a key per observed node. Nodes that are not visible (padding, or simply absent from the partial
observation) get the most negative score before the softmax and are never chosen: the policy
cannot act on something it cannot see.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

from learned.features import IGNORE

NO_OBJECT = -1  # a decoded slot that the verb does not use, or a batch row with no visible node


@dataclass
class ActionLogits:
    verb: torch.Tensor  # [B, V]
    objects: list[torch.Tensor]  # per slot: [B, N], invisible nodes at the dtype's minimum


@dataclass
class Decision:
    verb: torch.Tensor  # [B] long
    objects: torch.Tensor  # [B, max_arity] long node indices, NO_OBJECT where unused


def mask_invisible(scores: torch.Tensor, node_mask: torch.Tensor) -> torch.Tensor:
    return scores.masked_fill(~node_mask, torch.finfo(scores.dtype).min)


class ActionHeads(nn.Module):
    def __init__(self, width: int, node_width: int, verb_arity: list[int]) -> None:
        super().__init__()
        n_verbs = len(verb_arity)
        self.max_arity = max(1, max(verb_arity, default=1))
        self.register_buffer("verb_arity", torch.tensor(verb_arity, dtype=torch.long))
        self.verb = nn.Sequential(nn.Linear(width, width), nn.ReLU(), nn.Linear(width, n_verbs))
        self.verb_embedding = nn.Embedding(n_verbs, width)
        self.key = nn.Linear(node_width, width)
        # Slot k's query reads the context, the verb and the nodes already chosen.
        self.queries = nn.ModuleList(
            nn.Linear(width * 2 + node_width * k, width) for k in range(self.max_arity))
        self.scale = 1.0 / math.sqrt(width)

    def _object_scores(self, slot: int, context: torch.Tensor, verb: torch.Tensor,
                       keys: torch.Tensor, nodes: torch.Tensor, chosen: list[torch.Tensor],
                       node_mask: torch.Tensor) -> torch.Tensor:
        parts = [context, self.verb_embedding(verb)]
        batch = torch.arange(nodes.shape[0], device=nodes.device)
        parts += [nodes[batch, c.clamp(min=0)] for c in chosen]
        query = self.queries[slot](torch.cat(parts, dim=-1))
        scores = torch.einsum("bd,bnd->bn", query, keys) * self.scale
        return mask_invisible(scores, node_mask)

    def forward(self, context: torch.Tensor, nodes: torch.Tensor, node_mask: torch.Tensor,
                verb: torch.Tensor, objects: torch.Tensor) -> ActionLogits:
        """Teacher-forced logits: each slot is conditioned on the expert's earlier choices."""
        verb_logits = self.verb(context)
        keys = self.key(nodes)
        verb_in = verb.clamp(min=0)
        slots = []
        for k in range(self.max_arity):
            chosen = [objects[:, j] for j in range(k)]
            slots.append(self._object_scores(k, context, verb_in, keys, nodes, chosen, node_mask))
        return ActionLogits(verb_logits, slots)

    @torch.no_grad()
    def decode(self, context: torch.Tensor, nodes: torch.Tensor, node_mask: torch.Tensor,
               sample: torch.Tensor | None = None,
               generator: torch.Generator | None = None,
               draws: torch.Tensor | None = None) -> Decision:
        """Greedy decoding, or sampling for the rows where ``sample`` is True.

        An object slot never repeats an earlier slot's node, and never picks an invisible one.
        ``draws`` (``[B, 1 + max_arity]`` uniforms in [0, 1), float64): sample row ``b``'s verb
        and slot ``k`` by inverting its distribution's CDF at ``draws[b, 0]`` and
        ``draws[b, 1 + k]`` instead of drawing from ``generator``, so that what a row draws
        depends on that row alone and not on the batch it shares (evaluation gives each
        episode its own random stream).
        """
        def choose(logits: torch.Tensor, slot: int) -> torch.Tensor:
            pick = logits.argmax(-1)
            if sample is not None and bool(sample.any()):
                probs = torch.softmax(logits[sample], -1)
                if draws is None:
                    drawn = torch.multinomial(probs, 1, generator=generator).squeeze(-1)
                else:
                    drawn = inverse_cdf(probs, draws[sample, slot])
                pick = pick.clone()
                pick[sample] = drawn
            return pick

        verb = choose(self.verb(context), 0)
        keys = self.key(nodes)
        arity = self.verb_arity[verb]
        any_visible = node_mask.any(-1)
        chosen: list[torch.Tensor] = []
        mask = node_mask.clone()
        for k in range(self.max_arity):
            scores = self._object_scores(k, context, verb, keys, nodes, chosen, mask)
            pick = choose(scores, 1 + k)
            usable = any_visible & mask.any(-1) & (arity > k)
            pick = torch.where(usable, pick, torch.full_like(pick, NO_OBJECT))
            chosen.append(pick)
            rows = torch.nonzero(pick >= 0).squeeze(-1)
            mask[rows, pick[rows]] = False
        return Decision(verb, torch.stack(chosen, dim=1))


def inverse_cdf(probs: torch.Tensor, uniforms: torch.Tensor) -> torch.Tensor:
    """Row ``b``'s index ``i`` with ``cdf[i-1] <= u_b * total < cdf[i]``: a draw from ``probs``.

    Computed in float64 and scaled by each row's total, so a uniform just below 1 cannot fall
    past the last entry; the pick is clamped to the last entry of positive probability, so a
    zero-probability entry (an invisible node) is never chosen.
    """
    cdf = probs.double().cumsum(-1)
    target = (uniforms.double() * cdf[:, -1]).unsqueeze(-1)
    pick = torch.searchsorted(cdf, target, right=True).squeeze(-1)
    index = torch.arange(probs.shape[-1], device=probs.device)
    last = torch.where(probs > 0, index, torch.zeros_like(index)).amax(-1)
    return torch.minimum(pick, last)


def action_loss(logits: ActionLogits, verb: torch.Tensor, objects: torch.Tensor,
                label_counts: torch.Tensor | None = None
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Cross-entropy on the verb plus every object slot the expert filled.

    A later slot is scored only where the earlier ones were known, because it was conditioned on
    them; slots the verb does not use carry ``IGNORE`` and cost nothing.

    ``label_counts`` (``[verb, slot 1, ...]``: each term's labels over a whole batch of which
    these rows are one share) makes each term the share's sum over that count, so that the
    shares' losses, and their gradients, add up to the whole batch's (data-parallel training,
    ``learned/train.py``). A term the whole batch has is then present even where this share
    holds none of its labels (it is zero there).
    """
    ce = nn.functional.cross_entropy

    def term(scores: torch.Tensor, target: torch.Tensor, k: int) -> torch.Tensor:
        if label_counts is None:
            return ce(scores, target, ignore_index=IGNORE)
        return ce(scores, target, ignore_index=IGNORE, reduction="sum") \
            / label_counts[k].clamp(min=1)

    verb_loss = term(logits.verb, verb, 0)
    total = verb_loss
    parts = {"verb_loss": verb_loss.detach()}
    known = torch.ones_like(verb, dtype=torch.bool)
    for k, scores in enumerate(logits.objects):
        target = torch.where(known, objects[:, k], torch.full_like(objects[:, k], IGNORE))
        present = (target != IGNORE).any() if label_counts is None else label_counts[1 + k] > 0
        if present:
            loss_k = term(scores, target, 1 + k)
            total = total + loss_k
            parts[f"object{k + 1}_loss"] = loss_k.detach()
        known = known & (objects[:, k] != IGNORE)
    parts["loss"] = total.detach()
    return total, parts
