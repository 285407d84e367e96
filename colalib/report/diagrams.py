"""Fig. network: the actor and critic as they are built in ``colalib.learn.nets``, traced, not drawn by hand.

``layer_table`` runs one observation through a network with forward hooks on its leaf modules and records each
layer's type, settings, output shape and parameter count; ``fig_network`` draws those rows for the actor and the
critic side by side, marking the output head that COLA adapts by default.
"""

from __future__ import annotations

import pandas as pd
import torch
from torch import nn

from colalib.learn.nets import OBS_SHAPE, Actor, Critic


def _describe(m: nn.Module) -> str:
    if isinstance(m, nn.Conv2d):
        return f"Conv2d {m.in_channels}->{m.out_channels}, k{m.kernel_size[0]}, s{m.stride[0]}"
    if isinstance(m, nn.Linear):
        return f"Linear {m.in_features}->{m.out_features}"
    return type(m).__name__


@torch.no_grad()
def layer_table(net: nn.Module) -> pd.DataFrame:
    """One row per leaf module in forward order: name, layer, output shape (without batch), parameters."""
    rows, hooks = [], []
    for name, mod in net.named_modules():
        if len(list(mod.children())) == 0:
            hooks.append(mod.register_forward_hook(
                lambda m, i, o, name=name: rows.append({
                    "name": name, "layer": _describe(m), "output": "x".join(str(s) for s in o.shape[1:]),
                    "params": sum(p.numel() for p in m.parameters())})))
    try:
        net(torch.zeros((1, *OBS_SHAPE), dtype=torch.uint8))
    finally:
        for h in hooks:
            h.remove()
    return pd.DataFrame(rows)


def fig_network(actor: Actor | None = None, critic: Critic | None = None):
    """The two networks as stacks of boxes (input at the top); the actor's head is highlighted."""
    import matplotlib.pyplot as plt
    from matplotlib.patches import FancyBboxPatch

    nets = {"actor  pi(a|s; theta)": actor or Actor(), "critic  V(s)": critic or Critic()}
    tables = {k: layer_table(v) for k, v in nets.items()}
    n = max(len(t) for t in tables.values()) + 1
    fig, ax = plt.subplots(figsize=(6.4, 0.42 * n + 0.8))
    ax.set_xlim(0, 2)
    ax.set_ylim(-n - 0.6, 0.9)
    ax.axis("off")
    for col, (title, table) in enumerate(tables.items()):
        x = col + 0.06
        total = sum(p.numel() for p in nets[title].parameters())
        ax.text(x + 0.44, 0.55, f"{title}\n{total:,} parameters", ha="center", va="center", fontsize=7,
                weight="bold")
        items = [("input", "obs uint8 6x84x84 -> [-1, 1]", "x".join(map(str, OBS_SHAPE)), 0)]
        items += [(r.name, r.layer, r.output, r.params) for r in table.itertuples()]
        for i, (name, layer, shape, params) in enumerate(items):
            y = -i - 0.4
            head = name.startswith("head")
            color = "#cfe8cf" if head and col == 0 else "#f2f2f2" if name != "input" else "#dde6f2"
            ax.add_patch(FancyBboxPatch((x, y - 0.32), 0.88, 0.62, boxstyle="round,pad=0.01,rounding_size=0.04",
                                        fc=color, ec="0.35", lw=0.6))
            label = f"{layer}" + (f"   ({params:,})" if params else "")
            ax.text(x + 0.03, y, label, fontsize=5.8, va="center")
            ax.text(x + 0.85, y, shape, fontsize=5.5, va="center", ha="right", color="0.3")
            if i:
                ax.annotate("", (x + 0.44, y + 0.31), (x + 0.44, y + 0.68),
                            arrowprops={"arrowstyle": "->", "lw": 0.5, "color": "0.4"})
    ax.text(1.0, -n - 0.35, "green: the output head, the parameters COLA adapts by default (params='head'); "
            "params='all' adapts every actor layer", ha="center", fontsize=5.8, color="0.25")
    fig.tight_layout()
    return fig
