//! `coordigraph graph`: an agent's morphology graph as a table, Graphviz DOT or JSON.

use std::io::{self, Write};

use clap::Args;
use serde_json::Value;

use crate::envs::make_env;
use crate::graph::{
    EdgeKind, Morphology, NUM_GLOBAL_VECTORS, NUM_VECTOR_CHANNELS, SHAPE_DIM, SHAPE_FEATURES,
    VECTOR_CHANNELS,
};
use crate::run::apply_overrides;
use crate::sim::{Model, ObjectKind};

#[derive(Debug, Args)]
pub struct GraphArgs {
    /// Environment name (see `coordigraph envs`).
    #[arg(long)]
    env: String,
    /// Print the graph in Graphviz DOT (`| dot -Tsvg > graph.svg`).
    #[arg(long, conflicts_with = "json")]
    dot: bool,
    /// Print the morphology (nodes, types, edges, shape features) as JSON.
    #[arg(long)]
    json: bool,
    /// An environment setting, e.g. `--set model=my_hopper.xml` (value parsed as JSON, else a string).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    settings: Vec<String>,
}

pub fn run(args: GraphArgs) -> anyhow::Result<()> {
    let mut settings = Value::Object(Default::default());
    apply_overrides(&mut settings, &args.settings)?;
    let env = make_env(&args.env, &settings)?;
    let model = env.data().model();
    let morphology = Morphology::from_model(&env.spec().name, model)?;
    let stdout = io::stdout();
    let mut out = stdout.lock();
    let written = if args.json {
        serde_json::to_writer_pretty(&mut out, &morphology)
            .map_err(io::Error::from)
            .and_then(|()| writeln!(out))
    } else if args.dot {
        write_dot(&mut out, &morphology)
    } else {
        write_table(&mut out, &morphology, model, &env.spec().model_source)
    };
    super::envs::stdout_closed_is_success(written.and_then(|()| out.flush()).map_err(Into::into))
}

fn body_name(model: &Model, body: usize) -> String {
    model
        .name(ObjectKind::Body, body)
        .map_or_else(|| format!("#{body}"), str::to_string)
}

fn or_dash(value: Option<usize>) -> String {
    value.map_or_else(|| "-".into(), |v| v.to_string())
}

/// Undirected tree links (each appears as two directed edges).
fn links(m: &Morphology) -> Vec<(usize, usize)> {
    m.tree_edges
        .iter()
        .filter(|e| e.from < e.to)
        .map(|e| (e.from, e.to))
        .collect()
}

fn write_table(
    out: &mut impl Write,
    m: &Morphology,
    model: &Model,
    source: &str,
) -> io::Result<()> {
    let links = links(m);
    writeln!(
        out,
        "{}: {} nodes (root + {} joint nodes), {} node types, {} tree links ({} directed edges), {} actions",
        m.env_name,
        m.num_nodes(),
        m.num_nodes() - 1,
        m.node_types.len(),
        links.len(),
        m.tree_edges.len(),
        m.action_dim
    )?;
    writeln!(out, "model: {source}")?;

    writeln!(out, "\nnodes")?;
    writeln!(
        out,
        "{:>5}  {:<16} {:<14} {:<14} {:<16} {:>6}",
        "index", "name", "type", "body", "joint", "action"
    )?;
    for (i, node) in m.nodes.iter().enumerate() {
        let joint = node.joint.map_or_else(
            || "-".into(),
            |j| {
                model
                    .name(ObjectKind::Joint, j)
                    .map_or_else(|| format!("#{j}"), str::to_string)
            },
        );
        writeln!(
            out,
            "{i:>5}  {:<16} {:<14} {:<14} {:<16} {:>6}",
            node.name,
            m.node_types[node.node_type].name,
            body_name(model, node.body),
            joint,
            or_dash(node.action)
        )?;
    }

    writeln!(out, "\ntypes")?;
    writeln!(
        out,
        "{:>5}  {:<16} {:>7} {:>6}",
        "index", "name", "scalars", "nodes"
    )?;
    for (t, node_type) in m.node_types.iter().enumerate() {
        let count = m.nodes.iter().filter(|n| n.node_type == t).count();
        writeln!(
            out,
            "{t:>5}  {:<16} {:>7} {count:>6}",
            node_type.name, node_type.scalar_dim
        )?;
    }

    let skip = m
        .edges(true)
        .iter()
        .filter(|e| e.kind == EdgeKind::RootSkip && e.from == 0)
        .count();
    writeln!(
        out,
        "\ntree links (undirected; root_skip adds root links to {skip} more nodes)"
    )?;
    for (a, b) in &links {
        writeln!(
            out,
            "{a:>5} -- {b:<5} {} -- {}",
            m.nodes[*a].name, m.nodes[*b].name
        )?;
    }

    let layout = m.feature_layout();
    let scalars = layout.vector_offset;
    let vectors = layout.globals_offset - layout.vector_offset;
    writeln!(
        out,
        "\nfeatures per sample: {} = scalars {scalars} + vectors {vectors} ({} nodes × {NUM_VECTOR_CHANNELS} channels × 3) + globals {} (g, d)",
        layout.dim,
        m.num_nodes(),
        NUM_GLOBAL_VECTORS * 3
    )?;
    writeln!(out, "vector channels: {}", VECTOR_CHANNELS.join(", "))?;
    writeln!(
        out,
        "shape features: {SHAPE_DIM} per node ({})",
        SHAPE_FEATURES.join(", ")
    )
}

fn write_dot(out: &mut impl Write, m: &Morphology) -> io::Result<()> {
    writeln!(out, "graph {:?} {{", m.env_name)?;
    writeln!(out, "  node [shape=box, fontname=\"Helvetica\"];")?;
    for (i, node) in m.nodes.iter().enumerate() {
        let type_name = &m.node_types[node.node_type].name;
        let action = node
            .action
            .map_or_else(String::new, |a| format!(" · action {a}"));
        writeln!(
            out,
            "  n{i} [label={:?}];",
            format!("{i}: {}\n{type_name}{action}", node.name)
        )?;
    }
    for (a, b) in links(m) {
        writeln!(out, "  n{a} -- n{b};")?;
    }
    writeln!(out, "}}")
}
