"""Time our NerveNet written in PyTorch: forward + backward + Adam on one batch, printed as one JSON line.

The network is docs/graph-policies.md's NerveNet (the same definition src/policy/nervenet/ implements):
  input    per node type t: h0_n = [act(W_in,t x_n + b_in,t) (H - E), e_t (E)], x_n = [scalars_n, 7 vectors (21)]
  messages per edge kind k: M_k(h) = W2 act(W1 h + b1) + b2 on the sender's state, mean over a receiver's edges
  update   per node type t: h_v <- GRUCell_t(m_v, h_v), T times
  outputs  action mean of each actuated node: MLP_out(h_v) (one shared network, or one per node type)
  value    MLP_value(mean over nodes of h_n), on the actor's trunk or (--critic separate) on a trunk of its own
           (input networks, messages and GRUs with their own parameters); log sigma: one per joint node type
Rows are batched like ours: the (sample x node) rows of all nodes of one type form one matrix, so every per-type
network is one GEMM, and messages are computed once per sending node and gathered per edge.

The timed step is: zero the gradients, forward on a batch of flat feature rows, the loss
  L = -mean_i(log pi(a_i | s_i) * A_i) + 0.5 * mean_i((V(s_i) - R_i)^2)
on fixed random actions a, advantages A and returns R, backward, and one Adam step. After warm-up steps, the
median over the timed steps is reported.

The graph is a Morphology as JSON (src/graph/layout.rs): from `--graph FILE` (`-` reads stdin), or from
`coordigraph graph --env NAME --json` with `--env NAME` (`--coordigraph` names the binary).
"""

import argparse

from twin_common import VECTOR_CHANNELS, Twin, activations, mlp_builder, row_offsets
from twin_common import add_common_arguments, check_common_arguments, load_graph, message_edges

NAME = "nervenet_bench"


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_common_arguments(parser)
    parser.add_argument("--type-embedding", type=int, default=32)
    parser.add_argument("--node-hidden", type=int, default=64)
    parser.add_argument("--root-skip", action="store_true", help="add root<->node edges (their own message MLP)")
    parser.add_argument(
        "--critic",
        choices=("shared", "separate"),
        default="shared",
        help="the value head on the actor's trunk, or on a trunk of its own",
    )
    args = parser.parse_args()
    check_common_arguments(parser, args)
    if not 0 <= args.type_embedding < args.hidden:
        parser.error(f"--type-embedding must be in [0, --hidden), got {args.type_embedding}")
    return args


def load(args):
    return load_graph(args, NAME)


def build(args, graph):
    import torch
    from torch import nn

    activation, act = activations(args.activation)
    mlp = mlp_builder(activation)
    types, nodes = graph["node_types"], graph["nodes"]
    num_nodes, action_dim = len(nodes), graph["action_dim"]
    hidden, embed = args.hidden, args.type_embedding

    scalar_offsets, vector_offset, _, feature_dim = row_offsets(graph)

    def node_inputs(n):
        scalar_dim = types[nodes[n]["node_type"]]["scalar_dim"]
        vectors = vector_offset + n * VECTOR_CHANNELS * 3
        return list(range(scalar_offsets[n], scalar_offsets[n] + scalar_dim)) + list(
            range(vectors, vectors + VECTOR_CHANNELS * 3)
        )

    used_types = sorted({n["node_type"] for n in nodes})
    type_nodes = {t: [i for i, n in enumerate(nodes) if n["node_type"] == t] for t in used_types}
    # Concatenating the per-type blocks puts nodes in this order; `unpermute` restores node order.
    grouped = [i for t in used_types for i in type_nodes[t]]
    unpermute = [grouped.index(i) for i in range(num_nodes)]

    edges = message_edges(graph, args.root_skip)
    # One message network per edge kind the config enables, as ours registers them (even one with no edges).
    kinds = ["tree"] + (["root_skip"] if args.root_skip else [])
    sending_kinds = [k for k in kinds if any(kind == k for _, _, kind in edges)]
    in_degree = [0] * num_nodes
    for _, to, _ in edges:
        in_degree[to] += 1
    action_nodes = [None] * action_dim
    for i, n in enumerate(nodes):
        if n.get("action") is not None:
            action_nodes[n["action"]] = i
    actuated_types = sorted({nodes[i]["node_type"] for i in action_nodes})
    all_types = range(len(types))
    type_name = [ty["name"] for ty in types]  # module keys, so parameter names map onto ours by name

    class Trunk(nn.Module):
        """Input networks, messages and GRUs with the heads of `role`: "full" (action heads, log sigma and the value
        head), "actor" (no value head) or "critic" (the value head only), as ours builds each trunk."""

        def __init__(self, role):
            super().__init__()
            self.role = role
            # Registered for every node type (and every non-root type's output), with or without nodes, as
            # ours does, so both have the same parameters; only types with nodes are computed.
            self.input = nn.ModuleDict(
                {type_name[t]: nn.Linear(types[t]["scalar_dim"] + VECTOR_CHANNELS * 3, hidden - embed) for t in all_types}
            )
            self.embedding = nn.ParameterDict({type_name[t]: nn.Parameter(torch.randn(embed)) for t in all_types})
            self.message = nn.ModuleDict({k: mlp(hidden, [args.node_hidden], hidden) for k in kinds})
            self.gru = nn.ModuleDict({type_name[t]: nn.GRUCell(hidden, hidden) for t in all_types})
            if role != "critic":
                if args.output == "shared":
                    self.out = nn.ModuleDict({"shared": mlp(hidden, args.network, 1)})
                else:
                    self.out = nn.ModuleDict({type_name[t]: mlp(hidden, args.network, 1) for t in all_types if t != 0})
                # One log sigma per joint node type (types after the root), shared by that type's actions.
                self.log_std = nn.Parameter(torch.zeros(len(types) - 1))
            if role != "actor":
                self.value = mlp(hidden, args.network, 1)
            self.register_buffer("log_std_column", torch.tensor([nodes[i]["node_type"] - 1 for i in action_nodes]))
            # Index tensors (buffers: not parameters).
            for t in used_types:
                rows = torch.tensor([node_inputs(n) for n in type_nodes[t]])  # nodes_t x input width
                self.register_buffer(f"inputs_{t}", rows.reshape(-1))
                self.register_buffer(f"nodes_{t}", torch.tensor(type_nodes[t]))
            self.register_buffer("unpermute", torch.tensor(unpermute))
            for k in sending_kinds:
                senders = sorted({u for u, _, kind in edges if kind == k})
                self.register_buffer(f"senders_{k}", torch.tensor(senders))
                self.register_buffer(f"from_{k}", torch.tensor([senders.index(u) for u, _, kind in edges if kind == k]))
                self.register_buffer(f"to_{k}", torch.tensor([v for _, v, kind in edges if kind == k]))
            self.register_buffer("inv_in_degree", 1.0 / torch.tensor(in_degree, dtype=torch.get_default_dtype()).clamp(min=1))
            self.register_buffer("action_nodes", torch.tensor(action_nodes))
            if args.output == "separate":
                order = [a for t in actuated_types for a in range(action_dim) if nodes[action_nodes[a]]["node_type"] == t]
                for t in actuated_types:
                    mine = [a for a in range(action_dim) if nodes[action_nodes[a]]["node_type"] == t]
                    self.register_buffer(f"out_nodes_{t}", torch.tensor([action_nodes[a] for a in mine]))
                self.register_buffer("out_unpermute", torch.tensor([order.index(a) for a in range(action_dim)]))

        def per_type(self, fn):
            """Runs fn(t, nodes of type t) -> (nodes_t, batch, width) for every type; node order restored."""
            return torch.cat([fn(t, getattr(self, f"nodes_{t}")) for t in used_types], 0).index_select(0, self.unpermute)

        def forward(self, features):
            batch = features.shape[0]

            def initial(t, _):
                n_t = len(type_nodes[t])
                x = features.index_select(1, getattr(self, f"inputs_{t}")).reshape(batch, n_t, -1).transpose(0, 1)
                z = act(self.input[type_name[t]](x.reshape(n_t * batch, -1)))
                e = self.embedding[type_name[t]].expand(n_t * batch, embed)
                return torch.cat([z, e], 1).reshape(n_t, batch, hidden)

            h = self.per_type(initial)  # nodes x batch x hidden
            for _ in range(args.propagation_steps):
                aggregate = torch.zeros_like(h)
                for k in sending_kinds:
                    senders = h.index_select(0, getattr(self, f"senders_{k}"))
                    sent = self.message[k](senders.reshape(-1, hidden)).reshape(senders.shape)
                    per_edge = sent.index_select(0, getattr(self, f"from_{k}"))
                    aggregate = aggregate.index_add(0, getattr(self, f"to_{k}"), per_edge)
                m = aggregate * self.inv_in_degree[:, None, None]

                def update(t, idx, m=m, h=h):
                    cell = self.gru[type_name[t]]
                    rows_m, rows_h = m.index_select(0, idx), h.index_select(0, idx)
                    return cell(rows_m.reshape(-1, hidden), rows_h.reshape(-1, hidden)).reshape(len(idx), batch, hidden)

                h = self.per_type(update)
            value = self.value(h.mean(0)).squeeze(1) if self.role != "actor" else None
            if self.role == "critic":
                return None, value
            if args.output == "shared":
                acting = h.index_select(0, self.action_nodes)
                mean = self.out["shared"](acting.reshape(-1, hidden)).reshape(action_dim, batch)
            else:
                parts = []
                for t in actuated_types:
                    acting = h.index_select(0, getattr(self, f"out_nodes_{t}"))
                    parts.append(self.out[type_name[t]](acting.reshape(-1, hidden)).reshape(len(acting), batch))
                mean = torch.cat(parts, 0).index_select(0, self.out_unpermute)
            return (mean.transpose(0, 1), self.log_std.index_select(0, self.log_std_column)), value

    class NerveNet(nn.Module):
        """The policy: one full trunk, or an actor trunk and a critic trunk (`--critic separate`)."""

        def __init__(self):
            super().__init__()
            if args.critic == "shared":
                self.trunk = Trunk("full")
            else:
                self.trunk, self.critic = Trunk("actor"), Trunk("critic")

        def forward(self, features):
            (mean, log_std), value = self.trunk(features)
            if args.critic == "separate":
                _, value = self.critic(features)
            return mean, log_std, value

    return NerveNet(), feature_dim


def ours_name(torch_name):
    """Our parameter name (src/policy/nervenet/mod.rs) of one of this module's parameters: the actor's (or the
    only) trunk's by their own names, the separate critic's under `critic.`."""
    trunk, *parts = torch_name.split(".")
    return ("critic." if trunk == "critic" else "") + trunk_name(parts)


def trunk_name(parts):
    """Our name of a trunk's parameter, from PyTorch's name inside the trunk split at the dots."""
    head = parts[0]
    if head == "log_std":
        return "log_std"
    if head == "embedding":
        return f"embedding.{parts[1]}"
    if head == "input":
        return f"input.{parts[1]}.l0.{parts[2]}"
    if head == "gru":
        leaf, block = parts[2].split("_")  # weight_ih -> gru.{type}.ih.weight
        return f"gru.{parts[1]}.{block}.{leaf}"
    if head == "value":
        return f"value.l{int(parts[1]) // 2}.{parts[2]}"
    key, layer, leaf = parts[1], int(parts[2]) // 2, parts[3]  # Sequential: Linear, act, Linear, ...
    prefix = {"message": f"message.{key}", "out": "output" if key == "shared" else f"output.{key}"}[head]
    return f"{prefix}.l{layer}.{leaf}"


TWIN = Twin(NAME, "nervenet", parse_args, load, build, ours_name, lambda args: {
    "type_embedding": args.type_embedding,
    "node_hidden": args.node_hidden,
    "critic": args.critic,
})

if __name__ == "__main__":
    TWIN.main()
