"""Time our CoordiGraph written in PyTorch: forward + backward + Adam on one batch, printed as one JSON line.

The network is docs/graph-policies.md's CoordiGraph (the same definition src/policy/coordigraph/ implements),
with H = hidden, k = matrix_embedding, m = 7 vector channels, G = [g, d] (only [g] without directionality):
  input      per node type t: h0_n = act(W_in,t [x_n, s_n] + b_in,t), Z0_n = Z_n (3 x m)
  layer l    Z'_n = [Z_n W_z, G] (3 x k), P_n = Z'_n^T Z'_n, s_n = 1/(|P_n|_F + 1), Q_n = s_n P_n
             a_n = act(W_a [vech(Q_n), h_n, s_n] + b_a)                    (vech(P_n) with gram_norm output)
             m_v = sum_{u->v} act(W_s a_u + W_r a_v + b_m) / sqrt(deg(u) deg(v))
             h_v <- GRU_l(m_v, h_v)                       (gram_norm output: LN_l(h_v + s_v (GRU_l(m_v, h_v) - h_v)))
             Z_v <- Z_v + Z'_v C_v, C_v = reshape(W_c h_v + b_c) (k x m; times s_v with gram_norm output),
             on every layer but the last
  torque     invariant: MLP_out([vech(Q_v), h_v]) of the last layer; axis: <Z'_v MLP_out(h_v), axis_v>;
             times the last layer's s_v with torque_scale gram
  value      MLP_value(mean over nodes of h_n), on the actor's trunk or on a separate critic trunk
  log sigma  one parameter per joint node type, shared by that type's actions
subequivariant off (the ablation): no Z', no Gram matrix, no vector update; the node input is
[x_n, vec(Z_n), vec(G), s_n] and the invariant layer reads [h_n, s_n].

Rows are batched like ours: the (sample x node) rows of all nodes of one type form one matrix, so every per-type
network is one GEMM, the per-layer networks (shared by node types) are one GEMM over all (node x sample) rows, and
messages are projected once per node and gathered per edge with index_select / index_add.

The timed step is: zero the gradients, forward on a batch of flat feature rows, the loss
  L = -mean_i(log pi(a_i | s_i) * A_i) + 0.5 * mean_i((V(s_i) - R_i)^2)
on fixed random actions a, advantages A and returns R, backward, and one Adam step. After warm-up steps, the
median over the timed steps is reported.

The graph is a Morphology as JSON (src/graph/layout.rs): from `--graph FILE` (`-` reads stdin), or from
`coordigraph graph --env NAME --json` with `--env NAME` (`--coordigraph` names the binary).
"""

import argparse
import sys

from twin_common import VECTOR_CHANNELS, Twin, activations, mlp_builder, row_offsets
from twin_common import add_common_arguments, check_common_arguments, load_graph, message_edges

SHAPE_DIM = 9  # SHAPE_DIM in src/graph/layout.rs: the static shape features of a node's body
JOINT_AXIS_CHANNEL = 3  # JOINT_AXIS_CHANNEL in src/graph/layout.rs: the joint's world axis among the vectors
NAME = "coordigraph_bench"


def parse_args(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_common_arguments(parser)
    parser.add_argument("--node-hidden", type=int, default=64, help="width of the invariant layer's output")
    parser.add_argument("--critic", choices=("shared", "separate"), default="shared")
    parser.add_argument("--torque", choices=("invariant", "axis"), default="invariant")
    parser.add_argument("--gram-norm", choices=("input", "output"), default="input")
    parser.add_argument(
        "--torque-scale",
        choices=("raw", "gram"),
        default="raw",
        help="gram: the torques divided by the last layer's |P|_F + 1 (needs --gram-norm output)",
    )
    parser.add_argument("--matrix-embedding", type=int, default=32, help="k: channels of Z' (with g and d)")
    parser.add_argument(
        "--root-skip", action=argparse.BooleanOptionalAction, default=True, help="root<->node edges"
    )
    parser.add_argument(
        "--directionality", action=argparse.BooleanOptionalAction, default=True, help="d among the globals"
    )
    parser.add_argument(
        "--subequivariant",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="the Gram invariant and vector updates (off: raw vectors as scalars)",
    )
    args = parser.parse_args(argv)
    check_common_arguments(parser, args)
    # The config's own rules (CoordigraphConfig::validate in src/policy/config.rs).
    globals_ = 2 if args.directionality else 1
    if args.subequivariant and args.matrix_embedding < VECTOR_CHANNELS + globals_:
        parser.error(
            f"--matrix-embedding k = {args.matrix_embedding} leaves fewer mixed channels than the "
            f"{VECTOR_CHANNELS} input vector channels; use at least {VECTOR_CHANNELS + globals_}"
        )
    if not args.subequivariant and (args.torque == "axis" or args.gram_norm == "output"):
        parser.error("--torque axis and --gram-norm output need --subequivariant")
    if args.torque_scale == "gram" and args.gram_norm != "output":
        parser.error("--torque-scale gram needs --gram-norm output")
    return args


def load(args):
    """The graph, its source, stopping with a message naming the problem if it is unusable."""
    graph, source = load_graph(args, NAME)
    if len(graph.get("shape", [])) != len(graph["nodes"]) or any(len(s) != SHAPE_DIM for s in graph["shape"]):
        sys.exit(f"{NAME}: graph from {source}: `shape` must hold {SHAPE_DIM} features per node")
    edges = {(e["from"], e["to"]) for e in graph["tree_edges"]}
    for u, v in edges:
        if (v, u) not in edges:
            sys.exit(f"{NAME}: graph from {source}: tree edge {u} -> {v} has no reverse edge")
    return graph, source


def build(args, graph):
    """The policy module (actor trunk, and a critic trunk with `--critic separate`) and the feature row width."""
    import torch
    from torch import nn

    activation, act = activations(args.activation)
    mlp = mlp_builder(activation)
    types, nodes = graph["node_types"], graph["nodes"]
    num_nodes, action_dim = len(nodes), graph["action_dim"]
    hidden, k, m = args.hidden, args.matrix_embedding, VECTOR_CHANNELS
    tau, node_hidden = args.propagation_steps, args.node_hidden
    n_globals = 2 if args.directionality else 1
    equivariant, raw_gram = args.subequivariant, args.gram_norm == "output"
    q_width = k * (k + 1) // 2 if equivariant else 0
    type_name = [ty["name"] for ty in types]  # module keys, so parameter names map onto ours by name

    scalar_offsets, vector_offset, globals_offset, feature_dim = row_offsets(graph)
    global_columns = list(range(globals_offset, globals_offset + 3 * n_globals))  # g xyz, then d xyz

    def vector_columns(n):
        start = vector_offset + n * m * 3
        return list(range(start, start + m * 3))  # channel after channel, xyz

    def node_inputs(n):
        """The flat-row columns of node n's input before its shape features."""
        scalar_dim = types[nodes[n]["node_type"]]["scalar_dim"]
        columns = list(range(scalar_offsets[n], scalar_offsets[n] + scalar_dim))
        if not equivariant:
            columns += vector_columns(n) + global_columns
        return columns

    raw_width = 0 if equivariant else 3 * (m + n_globals)
    used_types = sorted({n["node_type"] for n in nodes})
    type_nodes = {t: [i for i, n in enumerate(nodes) if n["node_type"] == t] for t in used_types}
    # Concatenating the per-type blocks puts nodes in this order; `unpermute` restores node order.
    grouped = [i for t in used_types for i in type_nodes[t]]
    unpermute = [grouped.index(i) for i in range(num_nodes)]

    edges = message_edges(graph, args.root_skip)  # one message network per layer serves every edge kind
    in_degree = [0] * num_nodes
    for _, to, _ in edges:
        in_degree[to] += 1
    edge_weight = [1.0 / (in_degree[u] * in_degree[v]) ** 0.5 for u, v, _ in edges]
    action_nodes = [None] * action_dim
    for i, n in enumerate(nodes):
        if n.get("action") is not None:
            action_nodes[n["action"]] = i
    actuated_types = sorted({nodes[i]["node_type"] for i in action_nodes})
    all_types = range(len(types))
    # vech: the entries (i, j), i <= j, column after column of the triangle, as indices into a flat k x k matrix.
    vech = [i * k + j for j in range(k) for i in range(j + 1)]

    class Layer(nn.Module):
        """Propagation layer l: channel mix, invariant layer, messages, GRU (and LayerNorm), vector update."""

        def __init__(self, last):
            super().__init__()
            if equivariant:
                self.mix = nn.Linear(m, k - n_globals, bias=False)  # W_z: mixes channels, never xyz
            self.invariant = nn.Linear(q_width + hidden + SHAPE_DIM, node_hidden)
            self.message = nn.Linear(node_hidden, 2 * hidden, bias=False)  # [W_s | W_r]: outputs sender first
            self.message_bias = nn.Parameter(torch.zeros(hidden))
            self.gru = nn.GRUCell(hidden, hidden)
            if raw_gram:
                self.norm = nn.LayerNorm(hidden, eps=1e-5)
            if equivariant and not last:
                self.update = nn.Linear(hidden, k * m)  # output c*k + i is entry (i, c) of C

    class Trunk(nn.Module):
        """Input networks and propagation layers with the heads of one role: `full` (torque heads, log sigma,
        value), `actor` (no value) or `critic` (value only)."""

        def __init__(self, role):
            super().__init__()
            self.role = role
            # Registered for every node type (and every non-root type's output), with or without nodes, as
            # ours does, so both have the same parameters; only types with nodes are computed.
            self.input = nn.ModuleDict(
                {type_name[t]: nn.Linear(types[t]["scalar_dim"] + raw_width + SHAPE_DIM, hidden) for t in all_types}
            )
            self.layers = nn.ModuleList([Layer(last=l + 1 == tau) for l in range(tau)])
            if role != "critic":
                head_in, head_out = (q_width + hidden, 1) if args.torque == "invariant" else (hidden, k)
                if args.output == "shared":
                    self.out = nn.ModuleDict({"shared": mlp(head_in, args.network, head_out)})
                else:
                    self.out = nn.ModuleDict(
                        {type_name[t]: mlp(head_in, args.network, head_out) for t in all_types if t != 0}
                    )
                self.log_std = nn.Parameter(torch.zeros(len(types) - 1))
            if role != "actor":
                self.value = mlp(hidden, args.network, 1)

        def forward(self, features, bufs):
            """(action means, log sigma per action) or None, and values or None, for `features` (B x width)."""
            batch = features.shape[0]
            rows = num_nodes * batch

            def per_type(fn):
                """Runs fn(t) -> (nodes_t, batch, width) for every type with nodes; node order restored."""
                return torch.cat([fn(t) for t in used_types], 0).index_select(0, bufs.unpermute)

            def initial(t):
                n_t = len(type_nodes[t])
                x = features.index_select(1, getattr(bufs, f"inputs_{t}")).reshape(batch, n_t, -1).transpose(0, 1)
                shape = getattr(bufs, f"shape_{t}")[:, None, :].expand(n_t, batch, SHAPE_DIM)
                x = torch.cat([x, shape], 2).reshape(n_t * batch, -1)
                return act(self.input[type_name[t]](x)).reshape(n_t, batch, hidden)

            h = per_type(initial)  # nodes x batch x H
            shape = bufs.shape[:, None, :].expand(num_nodes, batch, SHAPE_DIM)
            if equivariant:
                # Z: nodes x batch x 3 x m; G: batch x 3 x |G|, the same for every node.
                z = features.index_select(1, bufs.vectors).reshape(batch, num_nodes, m, 3).permute(1, 0, 3, 2)
                g = features.index_select(1, bufs.globals).reshape(batch, n_globals, 3).transpose(1, 2)
                g = g[None].expand(num_nodes, batch, 3, n_globals)
                axis = z[..., JOINT_AXIS_CHANNEL]  # nodes x batch x 3: the input's joint axes
            for layer in self.layers:
                if equivariant:
                    z_prime = torch.cat([layer.mix(z), g], 3)  # nodes x batch x 3 x k
                    gram = torch.matmul(z_prime.transpose(2, 3), z_prime)  # P: nodes x batch x k x k
                    scale = 1.0 / (torch.linalg.matrix_norm(gram) + 1.0)  # s: nodes x batch
                    packed = gram.reshape(num_nodes, batch, k * k).index_select(2, bufs.vech)
                    if not raw_gram:
                        packed = packed * scale[..., None]  # vech(Q)
                    x = torch.cat([packed, h, shape], 2)
                else:
                    x = torch.cat([h, shape], 2)
                a = act(layer.invariant(x.reshape(rows, -1)))
                projected = layer.message(a).reshape(num_nodes, batch, 2 * hidden)
                sent = projected[..., :hidden].index_select(0, bufs.senders)
                received = projected[..., hidden:].index_select(0, bufs.receivers)
                per_edge = act(sent + received + layer.message_bias) * bufs.edge_weight[:, None, None]
                aggregate = torch.zeros_like(h).index_add(0, bufs.receivers, per_edge)
                new_h = layer.gru(aggregate.reshape(rows, hidden), h.reshape(rows, hidden)).reshape(h.shape)
                if raw_gram:
                    new_h = layer.norm(h + scale[..., None] * (new_h - h))
                h = new_h
                if equivariant and hasattr(layer, "update"):
                    c = layer.update(h.reshape(rows, hidden)).reshape(num_nodes, batch, m, k).transpose(2, 3)
                    if raw_gram:
                        c = c * scale[..., None, None]
                    z = z + torch.matmul(z_prime, c)
            value = self.value(h.mean(0)).squeeze(1) if self.role != "actor" else None
            if self.role == "critic":
                return None, value
            if args.torque == "invariant":
                head_input = torch.cat([packed, h], 2) if equivariant else h
            else:
                head_input = h

            def head(net, idx):
                """The torque of nodes `idx` (len(idx) x batch) from output network `net`."""
                out = net(head_input.index_select(0, idx).reshape(len(idx) * batch, -1))
                if args.torque == "invariant":
                    torque = out.reshape(len(idx), batch)
                else:
                    u = torch.matmul(z_prime.index_select(0, idx), out.reshape(len(idx), batch, k, 1))
                    torque = (u.squeeze(3) * axis.index_select(0, idx)).sum(2)  # <Z' w, axis>
                if args.torque_scale == "gram":
                    torque = torque * scale.index_select(0, idx)  # the last layer's s = 1/(|P|_F + 1)
                return torque

            if args.output == "shared":
                mean = head(self.out["shared"], bufs.action_nodes)
            else:
                parts = [head(self.out[type_name[t]], getattr(bufs, f"out_nodes_{t}")) for t in actuated_types]
                mean = torch.cat(parts, 0).index_select(0, bufs.out_unpermute)
            log_std = self.log_std.index_select(0, bufs.log_std_column)
            return (mean.transpose(0, 1), log_std), value

    class CoordiGraph(nn.Module):
        def __init__(self):
            super().__init__()
            if args.critic == "shared":
                self.actor = Trunk("full")
            else:
                self.actor = Trunk("actor")
                self.critic = Trunk("critic")  # parameters critic.*, after the actor's in ours
            # Index tensors (buffers: not parameters), shared by the trunks.
            self.bufs = nn.Module()
            bufs = self.bufs
            for t in used_types:
                bufs.register_buffer(f"inputs_{t}", torch.tensor([node_inputs(n) for n in type_nodes[t]]).reshape(-1))
                bufs.register_buffer(f"shape_{t}", torch.tensor([graph["shape"][n] for n in type_nodes[t]]))
            bufs.register_buffer("unpermute", torch.tensor(unpermute))
            bufs.register_buffer("shape", torch.tensor(graph["shape"]))
            bufs.register_buffer("vectors", torch.tensor([c for n in range(num_nodes) for c in vector_columns(n)]))
            bufs.register_buffer("globals", torch.tensor(global_columns))
            bufs.register_buffer("vech", torch.tensor(vech))
            bufs.register_buffer("senders", torch.tensor([u for u, _, _ in edges]))
            bufs.register_buffer("receivers", torch.tensor([v for _, v, _ in edges]))
            bufs.register_buffer("edge_weight", torch.tensor(edge_weight))
            bufs.register_buffer("action_nodes", torch.tensor(action_nodes))
            bufs.register_buffer("log_std_column", torch.tensor([nodes[i]["node_type"] - 1 for i in action_nodes]))
            if args.output == "separate":
                order = [a for t in actuated_types for a in range(action_dim) if nodes[action_nodes[a]]["node_type"] == t]
                for t in actuated_types:
                    mine = [a for a in range(action_dim) if nodes[action_nodes[a]]["node_type"] == t]
                    bufs.register_buffer(f"out_nodes_{t}", torch.tensor([action_nodes[a] for a in mine]))
                bufs.register_buffer("out_unpermute", torch.tensor([order.index(a) for a in range(action_dim)]))

        def forward(self, features):
            (mean, log_std), value = self.actor(features, self.bufs)
            if args.critic == "separate":
                _, value = self.critic(features, self.bufs)
            return mean, log_std, value

    return CoordiGraph(), feature_dim


def ours_name(torch_name):
    """Our parameter name (src/policy/coordigraph/mod.rs) of one of this module's parameters."""
    trunk, head, *parts = torch_name.split(".")
    prefix = "critic." if trunk == "critic" else ""
    if head == "log_std":
        return "log_std"
    if head == "input":
        return f"{prefix}input.{parts[0]}.l0.{parts[1]}"
    if head == "layers":
        layer, module, leaf = f"layer{parts[0]}", parts[1], parts[-1]
        if module == "message_bias":
            return f"{prefix}{layer}.message.bias"
        if module == "gru":
            weight_or_bias, block = leaf.split("_")  # weight_ih -> gru.ih.weight
            return f"{prefix}{layer}.gru.{block}.{weight_or_bias}"
        if module == "norm":
            return f"{prefix}{layer}.norm.{'gain' if leaf == 'weight' else 'bias'}"
        return f"{prefix}{layer}.{module}.{leaf}"  # mix, invariant, message, update
    if head == "value":
        return f"{prefix}value.l{int(parts[0]) // 2}.{parts[1]}"
    key, layer, leaf = parts[0], int(parts[1]) // 2, parts[2]  # out: Sequential of Linear, act, Linear, ...
    return f"{prefix}{'output' if key == 'shared' else f'output.{key}'}.l{layer}.{leaf}"


TWIN = Twin(NAME, "coordigraph", parse_args, load, build, ours_name, lambda args: {
    "node_hidden": args.node_hidden,
    "matrix_embedding": args.matrix_embedding,
    "critic": args.critic,
    "torque": args.torque,
    "gram_norm": args.gram_norm,
    "torque_scale": args.torque_scale,
    "directionality": args.directionality,
    "subequivariant": args.subequivariant,
})

if __name__ == "__main__":
    TWIN.main()
