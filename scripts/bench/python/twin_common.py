"""What the PyTorch twins (nervenet_bench.py, coordigraph_bench.py) share: their common command-line options, the
graph they read (a Morphology as JSON, src/graph/layout.rs), the float64 check against our forward pass, the
timed training step and the JSON line that reports it. Each twin brings its own network (`build`), its parameter
names in ours (`ours_name`) and its own options."""

import json
import statistics
import subprocess
import sys
import time

VECTOR_CHANNELS = 7  # VECTOR_CHANNELS in src/graph/layout.rs
GLOBAL_VECTORS = 2  # g and d follow the node blocks in a feature row
ACTIVATIONS = ("tanh", "relu", "elu")


def add_common_arguments(parser):
    """The options both twins take (the graph, the sizes they share, the timing and the check)."""
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument("--graph", help="Morphology JSON file, or - for stdin")
    source.add_argument("--env", help="run `coordigraph graph --env ENV --json` for the graph")
    parser.add_argument("--coordigraph", default="target/release/coordigraph", help="binary used with --env")
    parser.add_argument("--batch", type=int, default=512)
    parser.add_argument("--hidden", type=int, default=64)
    parser.add_argument("--network", default="64,64", help="hidden widths of the output and value MLPs")
    parser.add_argument("--output", choices=("shared", "separate"), default="shared")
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


def check_common_arguments(parser, args):
    """Parses `--network` into widths and stops, naming the option, on a size out of range."""
    try:
        args.network = [int(w) for w in args.network.split(",") if w.strip()]
    except ValueError:
        parser.error(f"--network must be comma-separated integers, got {args.network!r}")
    for name in ("batch", "hidden", "node_hidden", "propagation_steps", "threads", "iterations"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1, got {getattr(args, name)}")
    if any(w < 1 for w in args.network):
        parser.error(f"--network widths must be at least 1, got {args.network}")
    if args.warmup < 0:
        parser.error(f"--warmup must be at least 0, got {args.warmup}")


def load_graph(args, name):
    """The graph from `--graph` or `--env` and its source; stops with a message under `name` naming the problem."""
    if args.graph is not None:
        source = "stdin" if args.graph == "-" else args.graph
        try:
            text = sys.stdin.read() if args.graph == "-" else open(args.graph).read()
        except OSError as err:
            sys.exit(f"{name}: cannot read the graph {source}: {err}")
    else:
        source = f"{args.coordigraph} graph --env {args.env} --json"
        command = [args.coordigraph, "graph", "--env", args.env, "--json"]
        try:
            done = subprocess.run(command, capture_output=True, text=True)
        except OSError as err:
            sys.exit(f"{name}: cannot run {source}: {err} (build it with `cargo build --release`)")
        if done.returncode != 0:
            sys.exit(f"{name}: `{source}` failed ({done.returncode}): {done.stderr.strip()}")
        text = done.stdout
    try:
        graph = json.loads(text)
    except json.JSONDecodeError as err:
        sys.exit(f"{name}: the graph from {source} is not JSON: {err}")
    check_graph(graph, source, name)
    return graph, source


def check_graph(graph, source, name):
    """Stops with a message naming the problem unless `graph` is a usable Morphology."""

    def fail(problem):
        sys.exit(f"{name}: graph from {source}: {problem}")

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


def activations(name):
    """The activation `name` as a torch module class and as a function."""
    import torch
    from torch import nn

    return {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}[name], {
        "tanh": torch.tanh,
        "relu": torch.relu,
        "elu": nn.functional.elu,
    }[name]


def mlp_builder(activation):
    """`mlp(width_in, widths, width_out)`: Linear layers through the hidden `widths`, `activation` between them."""
    from torch import nn

    def mlp(width_in, widths, width_out):
        layers, width = [], width_in
        for w in widths:
            layers += [nn.Linear(width, w), activation()]
            width = w
        return nn.Sequential(*layers, nn.Linear(width, width_out))

    return mlp


def row_offsets(graph):
    """Where each node's inputs sit in a flat feature row, [scalars of all nodes][vectors: node, channel, xyz][g][d]
    (src/graph/layout.rs's FeatureLayout): each node's first scalar column, the vectors' and the globals' first
    columns, and the row's width."""
    types, nodes = graph["node_types"], graph["nodes"]
    scalar_offsets, offset = [], 0
    for node in nodes:
        scalar_offsets.append(offset)
        offset += types[node["node_type"]]["scalar_dim"]
    vector_offset = offset
    globals_offset = vector_offset + len(nodes) * VECTOR_CHANNELS * 3
    return scalar_offsets, vector_offset, globals_offset, globals_offset + GLOBAL_VECTORS * 3


def check_twin(twin, args, graph, path):
    """Loads our parameters (from the check file `path`) into the twin built in float64 and prints, as one JSON
    line, the largest differences between its forward pass and ours on our features."""
    import torch

    torch.set_default_dtype(torch.float64)
    try:
        reference = json.load(open(path))
    except (OSError, json.JSONDecodeError) as err:
        sys.exit(f"{twin.name}: cannot read the check file {path}: {err}")
    policy, feature_dim = twin.build(args, graph)
    ours = dict(reference["params"])
    with torch.no_grad():
        for name, param in policy.named_parameters():
            key = twin.ours_name(name)
            if key not in ours:
                sys.exit(f"{twin.name}: our parameters have no `{key}` (for PyTorch's `{name}`)")
            values = torch.tensor(ours.pop(key))
            if values.numel() != param.numel():
                sys.exit(f"{twin.name}: `{key}` has {values.numel()} values, PyTorch's `{name}` {param.numel()}")
            # Ours are column-major input x output, i.e. row-major output x input: PyTorch's layout.
            param.copy_(values.reshape(param.shape))
    if ours:
        sys.exit(f"{twin.name}: our parameters {sorted(ours)} have no PyTorch counterpart")
    features = torch.tensor(reference["features"])
    if features.shape[1] != feature_dim:
        sys.exit(f"{twin.name}: features have {features.shape[1]} columns, the graph's rows {feature_dim}")
    with torch.no_grad():
        mean, log_std, value = policy(features)
    result = {
        "check": twin.network,
        "rows": features.shape[0],
        "params": sum(p.numel() for p in policy.parameters()),
        "max_abs_mean_diff": (mean - torch.tensor(reference["mean"])).abs().max().item(),
        "max_abs_value_diff": (value - torch.tensor(reference["value"])).abs().max().item(),
        "max_abs_mean": mean.abs().max().item(),
        "max_abs_value": value.abs().max().item(),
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


class Twin:
    """One twin: its script `name`, the `network` it reports, its argument parser, its graph loader, its module
    builder, its parameter-name map and the sizes its JSON line adds to the shared ones."""

    def __init__(self, name, network, parse_args, load, build, ours_name, sizes):
        self.name, self.network = name, network
        self.parse_args, self.load, self.build, self.ours_name, self.sizes = parse_args, load, build, ours_name, sizes

    def main(self):
        """Checks against ours with `--check FILE`; otherwise times the training step and prints one JSON line."""
        args = self.parse_args()
        graph, source = self.load(args)
        if args.check:
            check_twin(self, args, graph, args.check)
            return

        import torch

        torch.set_num_threads(args.threads)
        torch.manual_seed(args.seed)
        policy, feature_dim = self.build(args, graph)
        times_ms = time_training_step(policy, feature_dim, graph["action_dim"], args)
        report = {
            "implementation": f"PyTorch {torch.__version__} (eager, CPU)",
            "network": self.network,
            "graph": source,
            "env": graph.get("env_name"),
            "nodes": len(graph["nodes"]),
            "edges": len(message_edges(graph, args.root_skip)),
            "params": sum(p.numel() for p in policy.parameters()),
            "batch": args.batch,
            "hidden": args.hidden,
            **self.sizes(args),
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
        print(json.dumps(report))
