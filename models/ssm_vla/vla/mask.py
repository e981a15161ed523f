"""The token layout of the SSM-VLA sequence and its attention mask: one function builds both variants.

The sequence is [C, V, Z_1 .. Z_N, A]: core context (history frame tokens, language, state), the VisualCoT queries,
the latent-plan queries of each keyframe, the action queries. Synergistic attention (the paper's Multi-modal
Synergistic Attention; rows attend to columns):

    row \\ column   C     V     Z_j          A
    C              yes   no    no           no      the core context is bidirectional and sees no query
    V              yes   yes   no           no      the predicted frame is a function of the past only
    Z_k            yes   yes   j <= k       no      the plan is causal across keyframes, full inside one
    A              yes   yes   yes (all)    yes     the action aggregates everything

Each token gets a level (C 0, V 1, Z_k 1 + k, A N + 2) and may attend exactly the tokens whose level is not above
its own: openpi's block-causal mask from per-token block starts (pi0.py make_attn_mask), in closed form. "causal"
is the paper's "Causal Atten." ablation: plain token-level causal attention over the same sequence. Because C
never looks at a query (in either variant), one pass of the trunk is exact at inference.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

MASKS = ("synergistic", "causal")


@dataclass(frozen=True)
class TokenLayout:
    context: int  # C: history frame tokens + language + proprio
    vision: int  # V: VisualCoT queries (0 without stage 1)
    latent_frames: int  # N keyframes of the plan (0 without stage 2)
    latent_tokens: int  # T tokens per keyframe
    action: int  # A: action queries

    @property
    def length(self) -> int:
        return self.context + self.vision + self.latent_frames * self.latent_tokens + self.action

    def slice(self, block: str) -> slice:
        """The positions of block "context", "vision", "latent" or "action" in the sequence."""
        starts = {"context": 0, "vision": self.context, "latent": self.context + self.vision,
                  "action": self.context + self.vision + self.latent_frames * self.latent_tokens}
        ends = {"context": self.context, "vision": starts["latent"], "latent": starts["action"],
                "action": self.length}
        if block not in starts:
            raise KeyError(f"no block {block!r}; the blocks are context, vision, latent, action")
        return slice(starts[block], ends[block])

    def levels(self) -> torch.Tensor:
        """The block level of every token (C 0, V 1, Z_k 1 + k for k = 1..N, A N + 2)."""
        n = self.latent_frames
        parts = [torch.zeros(self.context, dtype=torch.long), torch.ones(self.vision, dtype=torch.long),
                 (torch.arange(1, n + 1) + 1).repeat_interleave(self.latent_tokens),
                 torch.full((self.action,), n + 2, dtype=torch.long)]
        return torch.cat(parts)


def attention_mask(layout: TokenLayout, kind: str = "synergistic") -> torch.Tensor:
    """Boolean (L, L) mask, True = may NOT attend (torch.nn.Transformer's convention)."""
    if kind not in MASKS:
        raise ValueError(f"unknown attention mask {kind!r}; known: {', '.join(MASKS)}")
    if kind == "causal":
        return torch.ones(layout.length, layout.length, dtype=torch.bool).triu(1)
    level = layout.levels()
    return level[None, :] > level[:, None]
