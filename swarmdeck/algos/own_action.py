"""The actors' read of the critics: each critic on the stored joint input with its own
agent's action replaced by the actor's fresh one, without a per-agent copy of that input."""

import torch
from torch import Tensor

from swarmdeck.algos.common import BatchedMLP


def q_with_own_action(
    net: BatchedMLP,
    stored_in: Tensor,
    fresh: Tensor,
    stored: Tensor,
    obs_dim: int,
    own: Tensor | None = None,
) -> Tensor:
    """(N, b) every critic i of ``net`` on the stored joint input (b, In), whose first
    ``N * obs_dim`` columns are the joint observation and next ``2 N`` the joint action, with
    agent i's action replaced by its fresh one (``fresh`` (N, b, 2), ``stored`` (b, N, 2)).

    The critics' first layer is linear, so agent i's pre-activation is that of the stored
    input plus (fresh_i - stored_i) through the two weight rows of its own action: the large
    joint part is computed once, without a graph, and no per-agent copy of the joint input is
    built. Gradients reach ``fresh`` only; the critics' weights get none, as the actors' step
    must not move them. With twin critics, agent i's first critic (row i). A shared critic
    also reads each UAV's own input (``own``, (N, b, D + 2), as ``MADDPG.own_input`` makes
    it), whose action part moves with the fresh action as well.
    """
    entry, *rest = net.linears()
    N, D = fresh.shape[0], obs_dim
    agents = torch.arange(N, device=stored_in.device)
    with torch.no_grad():
        pre = entry(stored_in, first=True, agents=N)
        rows = N * D + 2 * agents[:, None] + torch.arange(2, device=stored_in.device)
        stack: Tensor = entry.weight
        if stack.shape[0] == 1:  # a shared critic's one weight, as every agent's (a view)
            stack = stack.expand(N, -1, -1)
        action_rows = stack[agents[:, None], rows]  # (N, 2, H): agent i's action rows
        if own is not None:
            pre = pre + net.own_product(own)
            assert net.own_weight is not None
            action_rows = action_rows + net.own_weight[:, D:]  # + the own input's (1, 2, H)
    x = pre + torch.bmm(fresh - stored.transpose(0, 1), action_rows)
    for layer in rest:
        x = layer(torch.relu(x), first=True, detached=True)
    q: Tensor = x[..., 0]
    return q
