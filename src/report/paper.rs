//! The seed paper's published numbers (docs/sources.md §7): Table 2's average rewards, and its column order.

/// Table 2's columns, left to right.
pub const TABLE2_ENVS: [&str; 7] = [
    "centipede_four",
    "humanoid",
    "half_cheetah",
    "centipede_six",
    "walker2d",
    "hopper",
    "centipede_ten",
];

/// Runs behind each of the paper's means (five CoordiGraph runs, five traditional-graph runs).
pub const PAPER_RUNS_PER_MEAN: usize = 5;

/// The paper's Table 2 means per policy kind, in [`TABLE2_ENVS`] order. It has no MLP row.
pub const TABLE2_MEANS: [(&str, [f64; 7]); 2] = [
    (
        "coordigraph",
        [5850.0, 1065.0, 7675.0, 6522.0, 4692.0, 3599.0, 4601.0],
    ),
    (
        "nervenet",
        [3969.0, 919.0, 5402.0, 4916.0, 3586.0, 2671.0, 3692.0],
    ),
];

/// The paper's mean for `policy` (a policy kind) on `env`, if it reports one.
pub fn paper_mean(policy: &str, env: &str) -> Option<f64> {
    let column = TABLE2_ENVS.iter().position(|e| *e == env)?;
    TABLE2_MEANS
        .iter()
        .find(|(kind, _)| *kind == policy)
        .map(|(_, means)| means[column])
}

/// Models in the paper's row order, with the names its tables use.
pub const MODEL_ORDER: [(&str, &str); 3] = [
    ("coordigraph", "CoordiGraph"),
    ("nervenet", "Traditional graph"),
    ("mlp", "MLP"),
];

/// A policy kind's display name: the paper's name where it has one, else the kind itself.
pub fn model_name(policy: &str) -> &str {
    MODEL_ORDER
        .iter()
        .find(|(kind, _)| *kind == policy)
        .map_or(policy, |(_, name)| name)
}

/// Sort key placing the paper's models first, in its order, then any others by name.
pub fn model_rank(policy: &str) -> (usize, &str) {
    let rank = MODEL_ORDER
        .iter()
        .position(|(kind, _)| *kind == policy)
        .unwrap_or(MODEL_ORDER.len());
    (rank, policy)
}

/// Sort key placing Table 2's agents first, in its column order, then any others by name.
pub fn env_rank(env: &str) -> (usize, &str) {
    let rank = TABLE2_ENVS
        .iter()
        .position(|e| *e == env)
        .unwrap_or(TABLE2_ENVS.len());
    (rank, env)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lookups_follow_reference_section_7() {
        assert_eq!(paper_mean("coordigraph", "hopper"), Some(3599.0));
        assert_eq!(paper_mean("nervenet", "centipede_ten"), Some(3692.0));
        assert_eq!(paper_mean("mlp", "hopper"), None);
        assert_eq!(paper_mean("coordigraph", "centipede_8"), None);
        assert_eq!(model_name("nervenet"), "Traditional graph");
        assert_eq!(model_name("other"), "other");
        let mut envs = ["hopper", "zeta", "centipede_four", "humanoid"];
        envs.sort_by_key(|e| env_rank(e));
        assert_eq!(envs, ["centipede_four", "humanoid", "hopper", "zeta"]);
        let mut models = ["mlp", "coordigraph", "nervenet"];
        models.sort_by_key(|m| model_rank(m));
        assert_eq!(models, ["coordigraph", "nervenet", "mlp"]);
    }
}
