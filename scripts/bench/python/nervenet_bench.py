"""Time our NerveNet written in PyTorch: forward + backward + Adam on one batch, printed as one JSON line.

The network is docs/graph-policies.md's NerveNet (the same definition src/policy/nervenet/ implements):
  input    per node type t: h0_n = [act(W_in,t x_n + b_in,t) (H - E), e_t (E)], x_n = [scalars_n, 7 vectors (21)]
  messages per edge kind k: M_k(h) = W2 act(W1 h + b1) + b2 on the sender's state, mean over a receiver's edges
  update   per node type t: h_v <- GRUCell_t(m_v, h_v), T times
  outputs  action mean of each actuated node: MLP_out(h_v) (one shared network, or one per node type)
  value    MLP_value(mean over nodes of h_n); log sigma: one parameter per joint node type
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
import json
import statistics
import subprocess
import sys
import time

VECTOR_CHANNELS = 7  # VECTOR_CHANNELS in src/graph/layout.rs
GLOBAL_VECTORS = 2  # g and d follow the node blocks in a feature row
ACTIVATIONS = ("tanh", "relu", "elu")


def parse_args():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--graph", help="Morphology JSON file, or - for stdin")
    source.add_argument("--env", help="run `coordigraph graph --env ENV --json` for the graph")
    parser.add_argument("--coordigraph", default="target/release/coordigraph", help="binary used with --env")
    parser.add_argument("--batch", type=int, default=512)
    parser.add_argument("--hidden", type=int, default=64)
    parser.add_argument("--type-embedding", type=int, default=32)
    parser.add_argument("--node-hidden", type=int, default=64)
    parser.add_argument("--network", default="64,64", help="hidden widths of the output and value MLPs")
    parser.add_argument("--output", choices=("shared", "separate"), default="shared")
    parser.add_argument("--root-skip", action="store_true", help="add root<->node edges (their own message MLP)")
    parser.add_argument("--propagation-steps", type=int, default=4)
    parser.add_argument("--activation", choices=ACTIVATIONS, default="tanh")
    parser.add_argument("--threads", type=int, default=2, help="torch intra-op threads")
    parser.add_argument("--warmup", type=int, default=5)
    parser.add_argument("--iterations", type=int, default=30)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--check",
        metavar="FILE",
        help="instead of timing: load our parameters and features from FILE (JSON: params by our names, features, "
        "mean, log_std, value), run the forward pass in float64 and print the largest differences from ours",
    )
    args = parser.parse_args()
    try:
        args.network = [int(w) for w in args.network.split(",") if w.strip()]
    except ValueError:
        parser.error(f"--network must be comma-separated integers, got {args.network!r}")
    for name in ("batch", "hidden", "node_hidden", "propagation_steps", "threads", "iterations"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if any(w < 1 for w in args.network):
        parser.error(f"--network widths must be at least 1, got {args.network}")
    if not 0 <= args.type_embedding < args.hidden:
        parser.error(f"--type-embedding must be in [0, --hidden), got {args.type_embedding}")
    if args.warmup < 0:
        parser.error(f"--warmup must be at least 0, got {args.warmup}")
    return args


def load_graph(args):
    if args.graph is not None:
        source = "stdin" if args.graph == "-" else args.graph
        try:
            text = sys.stdin.read() if args.graph == "-" else open(args.graph).read()
        except OSError as err:
            sys.exit(f"nervenet_bench: cannot read the graph {source}: {err}")
    else:
        source = f"{args.coordigraph} graph --env {args.env} --json"
        command = [args.coordigraph, "graph", "--env", args.env, "--json"]
        try:
            done = subprocess.run(command, capture_output=True, text=True)
        except OSError as err:
            sys.exit(f"nervenet_bench: cannot run {source}: {err} (build it with `cargo build --release`)")
        if done.returncode != 0:
            sys.exit(f"nervenet_bench: `{source}` failed ({done.returncode}): {done.stderr.strip()}")
        text = done.stdout
    try:
        graph = json.loads(text)
    except json.JSONDecodeError as err:
        sys.exit(f"nervenet_bench: the graph from {source} is not JSON: {err}")
    check_graph(graph, source)
    return graph, source


def check_graph(graph, source):
    """Stops with a message naming the problem unless `graph` is a usable Morphology."""

    def fail(problem):
        sys.exit(f"nervenet_bench: graph from {source}: {problem}")

    for key in ("node_types", "nodes", "tree_edges", "action_dim"):
        if key not in graph:
            fail(f"missing key `{key}` (expected a Morphology, src/graph/layout.rs)")
    types, nodes = graph["node_types"], graph["nodes"]
    if not nodes or nodes[0]["node_type"] != 0 or types[0]["name"] != "root":
        fail("node 0 must be the root, of type 0 named `root`")
    actions = sorted(n["action"] for n in nodes if n.get("action") is not None)
    if actions != list(range(graph["action_dim"])):
        fail(f"every action 0..{graph['action_dim']} needs exactly one node, found actions {actions}")
    for i, node in enumerate(nodes):
        if not 0 <= node["node_type"] < len(types):
            fail(f"node {i} has type {node['node_type']}, but there are {len(types)} types")
    for edge in graph["tree_edges"]:
        if not (0 <= edge["from"] < len(nodes) and 0 <= edge["to"] < len(nodes)):
            fail(f"edge {edge} names a node outside 0..{len(nodes)}")


def message_edges(graph, root_skip):
    """Directed edges (from, to, kind): the tree edges, plus root<->node edges for nodes not linked to the root."""
    edges = [(e["from"], e["to"], e["kind"]) for e in graph["tree_edges"]]
    if root_skip:
        linked = {e[1] for e in edges if e[0] == 0} | {e[0] for e in edges if e[1] == 0}
        for node in range(1, len(graph["nodes"])):
            if node not in linked:
                edges += [(0, node, "root_skip"), (node, 0, "root_skip")]
    return edges


def build(args, graph):
    import torch
    from torch import nn

    activation = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}[args.activation]
    act = {"tanh": torch.tanh, "relu": torch.relu, "elu": nn.functional.elu}[args.activation]
    types, nodes = graph["node_types"], graph["nodes"]
    num_nodes, action_dim = len(nodes), graph["action_dim"]
    hidden, embed = args.hidden, args.type_embedding

    def mlp(width_in, widths, width_out):
        layers, width = [], width_in
        for w in widths:
            layers += [nn.Linear(width, w), activation()]
            width = w
        return nn.Sequential(*layers, nn.Linear(width, width_out))

    # Where each node's inputs sit in a flat feature row: [scalars of all nodes][vectors: node, channel, xyz][g][d].
    scalar_offsets, offset = [], 0
    for node in nodes:
        scalar_offsets.append(offset)
        offset += types[node["node_type"]]["scalar_dim"]
    vector_offset = offset
    feature_dim = vector_offset + num_nodes * VECTOR_CHANNELS * 3 + GLOBAL_VECTORS * 3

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

    class NerveNet(nn.Module):
        def __init__(self):
            super().__init__()
            # Registered for every node type (and every non-root type's output), with or without nodes, as
            # ours does, so both have the same parameters; only types with nodes are computed.
            self.input = nn.ModuleDict(
                {type_name[t]: nn.Linear(types[t]["scalar_dim"] + VECTOR_CHANNELS * 3, hidden - embed) for t in all_types}
            )
            self.embedding = nn.ParameterDict({type_name[t]: nn.Parameter(torch.randn(embed)) for t in all_types})
            self.message = nn.ModuleDict({k: mlp(hidden, [args.node_hidden], hidden) for k in kinds})
            self.gru = nn.ModuleDict({type_name[t]: nn.GRUCell(hidden, hidden) for t in all_types})
            if args.output == "shared":
                self.out = nn.ModuleDict({"shared": mlp(hidden, args.network, 1)})
            else:
                self.out = nn.ModuleDict({type_name[t]: mlp(hidden, args.network, 1) for t in all_types if t != 0})
            self.value = mlp(hidden, args.network, 1)
            # One log sigma per joint node type (types after the root), shared by that type's actions.
            self.log_std = nn.Parameter(torch.zeros(len(types) - 1))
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
            if args.output == "shared":
                acting = h.index_select(0, self.action_nodes)
                mean = self.out["shared"](acting.reshape(-1, hidden)).reshape(action_dim, batch)
            else:
                parts = []
                for t in actuated_types:
                    acting = h.index_select(0, getattr(self, f"out_nodes_{t}"))
                    parts.append(self.out[type_name[t]](acting.reshape(-1, hidden)).reshape(len(acting), batch))
                mean = torch.cat(parts, 0).index_select(0, self.out_unpermute)
            value = self.value(h.mean(0)).squeeze(1)
            return mean.transpose(0, 1), self.log_std.index_select(0, self.log_std_column), value

    return NerveNet(), feature_dim


def ours_name(torch_name):
    """Our parameter name (src/policy/nervenet/mod.rs) of one of this module's parameters."""
    parts = torch_name.split(".")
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


def check_against_ours(args, graph, path):
    """Loads our parameters into the PyTorch twin and compares both forward passes (float64)."""
    import torch

    torch.set_default_dtype(torch.float64)
    try:
        reference = json.load(open(path))
    except (OSError, json.JSONDecodeError) as err:
        sys.exit(f"nervenet_bench: cannot read the check file {path}: {err}")
    policy, feature_dim = build(args, graph)
    ours = dict(reference["params"])
    with torch.no_grad():
        for name, param in policy.named_parameters():
            key = ours_name(name)
            if key not in ours:
                sys.exit(f"nervenet_bench: our parameters have no `{key}` (for PyTorch's `{name}`)")
            values = torch.tensor(ours.pop(key))
            if values.numel() != param.numel():
                sys.exit(f"nervenet_bench: `{key}` has {values.numel()} values, PyTorch's `{name}` {param.numel()}")
            # Ours are column-major input x output, i.e. row-major output x input: PyTorch's layout.
            param.copy_(values.reshape(param.shape))
    if ours:
        sys.exit(f"nervenet_bench: our parameters {sorted(ours)} have no PyTorch counterpart")
    features = torch.tensor(reference["features"])
    if features.shape[1] != feature_dim:
        sys.exit(f"nervenet_bench: features have {features.shape[1]} columns, the graph's rows {feature_dim}")
    with torch.no_grad():
        mean, log_std, value = policy(features)
    result = {
        "check": "nervenet",
        "rows": features.shape[0],
        "max_abs_mean_diff": (mean - torch.tensor(reference["mean"])).abs().max().item(),
        "max_abs_value_diff": (value - torch.tensor(reference["value"])).abs().max().item(),
        "max_abs_mean": mean.abs().max().item(),
    }
    if "log_std" in reference:  # log sigma per action, as our forward pass expands it
        result["max_abs_log_std_diff"] = (log_std - torch.tensor(reference["log_std"])).abs().max().item()
    print(json.dumps(result))


def time_training_step(policy, feature_dim, action_dim, args):
    """The timed step of both twins: `args.warmup` untimed, then `args.iterations` timed steps of zeroing the
    gradients, the forward pass on fixed random feature rows, the loss, backward and one Adam step. Returns the
    milliseconds of each timed step."""
    import torch

    optimizer = torch.optim.Adam(policy.parameters(), lr=3e-4, eps=1e-5)

    batch = args.batch
    features = torch.randn(batch, feature_dim)
    actions = torch.randn(batch, action_dim)
    advantages = torch.randn(batch)
    returns = torch.randn(batch)

    def train_step():
        optimizer.zero_grad(set_to_none=False)
        mean, log_std, value = policy(features)
        log_prob = torch.distributions.Normal(mean, log_std.exp()).log_prob(actions).sum(1)
        loss = -(log_prob * advantages).mean() + 0.5 * ((value - returns) ** 2).mean()
        loss.backward()
        optimizer.step()
        return loss

    for _ in range(args.warmup):
        train_step()
    times_ms = []
    for _ in range(args.iterations):
        start = time.perf_counter()
        train_step()
        times_ms.append(1e3 * (time.perf_counter() - start))
    return times_ms


def main():
    args = parse_args()
    graph, source = load_graph(args)
    if args.check:
        check_against_ours(args, graph, args.check)
        return

    import torch

    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    policy, feature_dim = build(args, graph)
    times_ms = time_training_step(policy, feature_dim, graph["action_dim"], args)
    batch = args.batch
    print(
        json.dumps(
            {
                "implementation": f"PyTorch {torch.__version__} (eager, CPU)",
                "network": "nervenet",
                "graph": source,
                "env": graph.get("env_name"),
                "nodes": len(graph["nodes"]),
                "edges": len(message_edges(graph, args.root_skip)),
                "params": sum(p.numel() for p in policy.parameters()),
                "batch": batch,
                "hidden": args.hidden,
                "type_embedding": args.type_embedding,
                "node_hidden": args.node_hidden,
                "network_widths": args.network,
                "output": args.output,
                "root_skip": args.root_skip,
                "propagation_steps": args.propagation_steps,
                "activation": args.activation,
                "threads": torch.get_num_threads(),
                "warmup": args.warmup,
                "iterations": args.iterations,
                "median_ms": statistics.median(times_ms),
                "min_ms": min(times_ms),
                "mean_ms": statistics.fmean(times_ms),
                "loss": "-mean(logp*adv) + 0.5*mean((v-ret)^2), then Adam",
            }
        )
    )


if __name__ == "__main__":
    main()
