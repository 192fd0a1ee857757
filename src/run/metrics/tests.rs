//! Tests of the metrics logger: CSV round trip, key checks, the MCAP file's contents, resume truncation.

use std::collections::BTreeMap;
use std::fs;

use super::*;

fn metadata() -> RunMetadata {
    RunMetadata {
        config_json: "{\"env\": {\"name\": \"hopper\"}, \"run\": {\"seed\": 3}}\n".into(),
        build_json: "{\"git_commit\": \"abc123\"}\n".into(),
    }
}

/// A deterministic stand-in for a training iteration's metrics, with an evaluation every 4th iteration and
/// no finished episode in the first.
fn row(iteration: u64) -> MetricRow {
    let x = iteration as f64;
    let mut row = MetricRow::standard(iteration, iteration * 2048);
    row.set(keys::POLICY_LOSS, -0.01 * x)
        .set(keys::VALUE_LOSS, 1.0 / (x + 3.0))
        .set(keys::ENTROPY, 8.5 - 0.1 * x)
        .set(keys::APPROX_KL, 1.25e-7 * x)
        .set(keys::OLD_APPROX_KL, 0.1 + 0.2)
        .set(keys::CLIP_FRACTION, 0.0)
        .set(keys::EXPLAINED_VARIANCE, -0.0)
        .set(keys::LEARNING_RATE, 3e-4 * (1.0 - x / 100.0))
        .set(keys::GRAD_NORM, 1e300)
        .set(keys::KL_PENALTY, 0.0);
    if iteration > 1 {
        row.set(keys::EPISODIC_RETURN, 100.0 * x.sqrt())
            .set(keys::EPISODIC_LENGTH, 230.0);
    }
    if iteration % 4 == 0 {
        row.set(keys::EVAL_RETURN_MEAN, 812.3 + x)
            .set(keys::EVAL_RETURN_STD, 12.5)
            .set(keys::EVAL_EPISODES, 10.0);
    }
    row
}

fn time(iteration: u64) -> u64 {
    1_700_000_000_000_000_000 + iteration * 1_000_000_000
}

fn log_rows(logger: &mut MetricsLogger, iterations: std::ops::RangeInclusive<u64>) {
    for iteration in iterations {
        logger.log_at(&row(iteration), time(iteration)).unwrap();
    }
}

struct McapContents {
    /// topic → (schema name, schema encoding, message encoding).
    channels: BTreeMap<String, (String, String, String)>,
    /// (topic, sequence, log time, JSON) in file order.
    messages: Vec<(String, u32, u64, serde_json::Value)>,
    metadata: BTreeMap<String, BTreeMap<String, String>>,
}

fn read_mcap(path: &Path) -> McapContents {
    let bytes = fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap()
        .expect("a summary section");
    let channels = summary
        .channels
        .values()
        .map(|channel| {
            let schema = channel.schema.as_ref().expect("every channel has a schema");
            serde_json::from_slice::<serde_json::Value>(&schema.data).expect("the schema is JSON");
            (
                channel.topic.clone(),
                (
                    schema.name.clone(),
                    schema.encoding.clone(),
                    channel.message_encoding.clone(),
                ),
            )
        })
        .collect();
    let messages = mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|message| {
            let message = message.unwrap();
            (
                message.channel.topic.clone(),
                message.sequence,
                message.log_time,
                serde_json::from_slice(&message.data).unwrap(),
            )
        })
        .collect();
    let metadata = summary
        .metadata_indexes
        .iter()
        .map(|index| {
            let record = mcap::read::metadata(&bytes, index).unwrap();
            (record.name, record.metadata)
        })
        .collect();
    McapContents {
        channels,
        messages,
        metadata,
    }
}

#[test]
fn rows_round_trip_through_the_csv() {
    let dir = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(dir.path(), &metadata()).unwrap();
    log_rows(&mut logger, 1..=5);
    assert_eq!((logger.rows(), logger.last_iteration()), (5, Some(5)));
    logger.finish().unwrap();

    let rows = read_metrics_csv(dir.path().join(METRICS_CSV)).unwrap();
    let expected: Vec<MetricRow> = (1..=5).map(row).collect();
    assert_eq!(rows, expected);
    // Bit for bit, including the sign of zero.
    assert!(rows[0]
        .get(keys::EXPLAINED_VARIANCE)
        .unwrap()
        .is_sign_negative());

    let text = fs::read_to_string(dir.path().join(METRICS_CSV)).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert_eq!(
        header,
        format!("iteration,global_step,{}", STANDARD_KEYS.join(","))
    );
    let first = lines.next().unwrap();
    assert!(first.starts_with("1,2048,-0.01,"), "{first}");
    // No finished episode and no evaluation: empty cells, never NaN.
    assert!(
        first.contains(",0.30000000000000004,0.0,-0.0,,,"),
        "{first}"
    );
    assert!(first.ends_with(",1e300,0.0,,,"), "{first}");
    assert!(!text.contains("NaN"));
    assert!(
        !text.contains("1700000000"),
        "wall-clock time stays out of metrics.csv"
    );

    let timing = fs::read_to_string(dir.path().join(TIMING_CSV)).unwrap();
    assert_eq!(
        timing.lines().take(2).collect::<Vec<_>>(),
        [
            "iteration,global_step,unix_time_ns",
            "1,2048,1700000001000000000"
        ]
    );
}

#[test]
fn non_finite_values_round_trip_through_the_csv() {
    let dir = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(dir.path(), &metadata()).unwrap();
    let mut diverged = MetricRow::new(1, 10);
    diverged
        .set("value_loss", f64::INFINITY)
        .set("policy_loss", f64::NAN);
    logger.log_at(&diverged, 0).unwrap();
    logger.finish().unwrap();
    let rows = read_metrics_csv(dir.path().join(METRICS_CSV)).unwrap();
    assert_eq!(rows[0].get("value_loss"), Some(f64::INFINITY));
    assert!(rows[0].get("policy_loss").unwrap().is_nan());
    // JSON cannot hold them: the MCAP message leaves them out.
    let mcap = read_mcap(&dir.path().join(METRICS_MCAP));
    assert!(mcap.messages.is_empty(), "{:?}", mcap.messages);
}

/// A row with the keys `keys` (in that order), each valued from the iteration and its position.
fn row_with(iteration: u64, keys: &[&str]) -> MetricRow {
    let mut row = MetricRow::new(iteration, iteration * 10);
    for (index, key) in keys.iter().enumerate() {
        row.set(key, iteration as f64 + index as f64 * 0.25);
    }
    row
}

fn csv_text(dir: &Path) -> String {
    fs::read_to_string(dir.join(METRICS_CSV)).unwrap()
}

#[test]
fn rows_are_written_under_the_files_columns_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(dir.path(), &metadata()).unwrap();
    logger.log_at(&row_with(1, &["a", "b", "c"]), 0).unwrap();
    // Another order, and a key missing: the file's columns stay, the missing cell is empty.
    logger.log_at(&row_with(2, &["c", "a", "b"]), 0).unwrap();
    logger.log_at(&row_with(3, &["a", "c"]), 0).unwrap();
    logger.log_at(&MetricRow::new(4, 40), 0).unwrap();
    logger.finish().unwrap();
    assert_eq!(
        csv_text(dir.path()),
        "iteration,global_step,a,b,c\n1,10,1.0,1.25,1.5\n2,20,2.25,2.5,2.0\n3,30,3.0,,3.25\n4,40,,,\n"
    );
    let rows = read_metrics_csv(dir.path().join(METRICS_CSV)).unwrap();
    assert_eq!(rows[2].get("b"), None);
    assert_eq!(rows[2].get("c"), Some(3.25));
}

#[test]
fn a_row_with_a_new_key_widens_the_file_in_place() {
    let dir = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(dir.path(), &metadata()).unwrap();
    logger.log_at(&row_with(1, &["a", "c"]), time(1)).unwrap();
    logger.log_at(&row_with(2, &["a", "c"]), time(2)).unwrap();
    // `b` goes where the row has it, after `a`; `d` first, as the row's first key.
    logger
        .log_at(&row_with(3, &["d", "a", "b", "c"]), time(3))
        .unwrap();
    logger.log_at(&row_with(4, &["a", "c"]), time(4)).unwrap();
    assert_eq!((logger.rows(), logger.last_iteration()), (4, Some(4)));
    logger.finish().unwrap();
    assert_eq!(
        csv_text(dir.path()),
        "iteration,global_step,d,a,b,c\n\
         1,10,,1.0,,1.25\n\
         2,20,,2.0,,2.25\n\
         3,30,3.0,3.25,3.5,3.75\n\
         4,40,,4.0,,4.25\n"
    );
    assert!(!dir.path().join("metrics.csv.tmp").exists());
    assert!(!dir.path().join("metrics.mcap.tmp").exists());
    assert_eq!(
        fs::read_to_string(dir.path().join(TIMING_CSV))
            .unwrap()
            .lines()
            .count(),
        5
    );
    // The MCAP file was rebuilt with the new keys: one channel, every row once, at its own time.
    let mcap = read_mcap(&dir.path().join(METRICS_MCAP));
    assert_eq!(mcap.channels.len(), 1);
    let messages: Vec<_> = mcap
        .messages
        .iter()
        .map(|(topic, sequence, log_time, json)| (topic.as_str(), *sequence, *log_time, json))
        .collect();
    assert_eq!(messages.len(), 4);
    assert_eq!(
        messages.iter().map(|m| m.1).collect::<Vec<_>>(),
        [0, 1, 2, 3]
    );
    assert_eq!(
        messages.iter().map(|m| m.2).collect::<Vec<_>>(),
        (1..=4).map(time).collect::<Vec<_>>()
    );
    assert_eq!(
        *messages[2].3,
        serde_json::json!({"iteration": 3, "global_step": 30, "d": 3.0, "a": 3.25, "b": 3.5, "c": 3.75})
    );
    assert_eq!(
        *messages[0].3,
        serde_json::json!({"iteration": 1, "global_step": 10, "a": 1.0, "c": 1.25})
    );
}

/// A run logged iterations 1–6 with `old` keys and its last checkpoint is iteration 4's; it is resumed by a
/// binary that logs `new` keys for iterations 5–8. Returns the run directory.
fn resumed_with_other_keys(old: &[&str], new: &[&str]) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(dir.path(), &metadata()).unwrap();
    for iteration in 1..=6 {
        logger
            .log_at(&row_with(iteration, old), time(iteration))
            .unwrap();
    }
    drop(logger);
    let mut logger = MetricsLogger::resume(dir.path(), 4, &metadata()).unwrap();
    for iteration in 5..=8 {
        logger
            .log_at(&row_with(iteration, new), time(iteration))
            .unwrap();
    }
    logger.finish().unwrap();
    dir
}

#[test]
fn a_run_resumed_by_a_binary_that_logs_a_new_metric_gains_its_column() {
    let dir = resumed_with_other_keys(&["a", "c"], &["a", "b", "c"]);
    assert_eq!(
        csv_text(dir.path()),
        "iteration,global_step,a,b,c\n\
         1,10,1.0,,1.25\n\
         2,20,2.0,,2.25\n\
         3,30,3.0,,3.25\n\
         4,40,4.0,,4.25\n\
         5,50,5.0,5.25,5.5\n\
         6,60,6.0,6.25,6.5\n\
         7,70,7.0,7.25,7.5\n\
         8,80,8.0,8.25,8.5\n"
    );
    let rows = read_metrics_csv(dir.path().join(METRICS_CSV)).unwrap();
    assert_eq!((rows[3].get("b"), rows[4].get("b")), (None, Some(5.25)));
    let mcap = read_mcap(&dir.path().join(METRICS_MCAP));
    assert_eq!(mcap.messages.len(), 8);
    assert!(mcap.messages[3].3.get("b").is_none());
    assert_eq!(mcap.messages[7].3["b"], serde_json::json!(8.25));
    assert_eq!(mcap.messages[7].2, time(8));

    // Resuming the widened file again keeps its rows and columns as they are.
    let mut logger = MetricsLogger::resume(dir.path(), 8, &metadata()).unwrap();
    assert_eq!(logger.rows(), 8);
    logger.log_at(&row_with(9, &["a", "b", "c"]), 0).unwrap();
    logger.finish().unwrap();
    assert!(csv_text(dir.path()).ends_with("8,80,8.0,8.25,8.5\n9,90,9.0,9.25,9.5\n"));
}

#[test]
fn a_run_resumed_by_a_binary_that_no_longer_logs_a_metric_leaves_its_cells_empty() {
    let dir = resumed_with_other_keys(&["a", "b", "c"], &["a", "c"]);
    assert_eq!(
        csv_text(dir.path()),
        "iteration,global_step,a,b,c\n\
         1,10,1.0,1.25,1.5\n\
         2,20,2.0,2.25,2.5\n\
         3,30,3.0,3.25,3.5\n\
         4,40,4.0,4.25,4.5\n\
         5,50,5.0,,5.25\n\
         6,60,6.0,,6.25\n\
         7,70,7.0,,7.25\n\
         8,80,8.0,,8.25\n"
    );
    let mcap = read_mcap(&dir.path().join(METRICS_MCAP));
    assert_eq!(mcap.messages[3].3["b"], serde_json::json!(4.25));
    assert!(mcap.messages[4].3.get("b").is_none());
}

#[test]
fn a_run_resumed_with_standard_rows_and_one_more_metric_matches_a_fresh_runs_header() {
    // The trainer's rows: the standard keys, then its own; a newer binary logs `kl_coef` among them.
    let old = |iteration| {
        let mut row = row(iteration);
        row.set("updates", 40.0).set("gram_norm_l0", 0.5);
        row
    };
    let new = |iteration| {
        let mut row = row(iteration);
        row.set("updates", 40.0)
            .set("kl_coef", 0.2)
            .set("gram_norm_l0", 0.5);
        row
    };
    let dir = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(dir.path(), &metadata()).unwrap();
    logger.log_at(&old(1), time(1)).unwrap();
    drop(logger);
    let mut logger = MetricsLogger::resume(dir.path(), 1, &metadata()).unwrap();
    logger.log_at(&new(2), time(2)).unwrap();
    logger.finish().unwrap();

    let fresh = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(fresh.path(), &metadata()).unwrap();
    logger.log_at(&new(1), time(1)).unwrap();
    logger.finish().unwrap();
    let header = |dir: &Path| csv_text(dir).lines().next().unwrap().to_string();
    assert_eq!(header(dir.path()), header(fresh.path()));
    assert!(header(dir.path()).ends_with(",updates,kl_coef,gram_norm_l0"));
    let rows = read_metrics_csv(dir.path().join(METRICS_CSV)).unwrap();
    assert_eq!(
        (rows[0].get("kl_coef"), rows[1].get("kl_coef")),
        (None, Some(0.2))
    );
    assert_eq!(
        rows[0].get(keys::POLICY_LOSS),
        row(1).get(keys::POLICY_LOSS)
    );
}

#[test]
fn widened_keys_keep_the_columns_order_and_place_new_keys_after_their_predecessor() {
    let columns: Vec<String> = ["a", "b", "c"].map(String::from).to_vec();
    let widened = |keys: &[&str]| widened_keys(&columns, &row_with(1, keys));
    assert_eq!(widened(&["a", "b", "c"]), columns);
    assert_eq!(widened(&["c"]), columns);
    assert_eq!(
        widened(&["a", "x", "b", "c", "y"]),
        ["a", "x", "b", "c", "y"]
    );
    assert_eq!(
        widened(&["x", "c", "y", "a", "z"]),
        ["x", "a", "z", "b", "c", "y"]
    );
}

#[test]
fn bad_keys_are_rejected() {
    let dir = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(dir.path(), &metadata()).unwrap();
    for key in ["", "Loss", "a,b", "iteration", "global_step", "x y"] {
        let mut row = MetricRow::new(1, 1);
        row.set(key, 1.0);
        let error = logger.log_at(&row, 0).unwrap_err();
        assert!(
            matches!(error, MetricsError::InvalidKey(_)),
            "{key:?}: {error}"
        );
    }
    let mut row = MetricRow::new(1, 1);
    row.values = vec![("a".into(), Some(1.0)), ("a".into(), Some(2.0))];
    assert!(matches!(
        logger.log_at(&row, 0).unwrap_err(),
        MetricsError::DuplicateKey(_)
    ));
    assert_eq!(fs::read(dir.path().join(METRICS_CSV)).unwrap(), b"");
}

#[test]
fn set_keeps_a_keys_place() {
    let mut row = MetricRow::standard(1, 1);
    row.set(keys::ENTROPY, 2.0)
        .set("custom", 1.0)
        .set(keys::ENTROPY, None);
    assert_eq!(row.keys().nth(2), Some(keys::ENTROPY));
    assert_eq!(row.get(keys::ENTROPY), None);
    assert_eq!(row.keys().last(), Some("custom"));
    assert_eq!(row.values.len(), STANDARD_KEYS.len() + 1);
}

#[test]
fn a_logger_never_replaces_existing_metrics() {
    let dir = tempfile::tempdir().unwrap();
    MetricsLogger::create(dir.path(), &metadata())
        .unwrap()
        .finish()
        .unwrap();
    assert!(matches!(
        MetricsLogger::create(dir.path(), &metadata()),
        Err(MetricsError::Io {
            action: "create",
            ..
        })
    ));
}

#[test]
fn the_mcap_file_has_channels_schemas_messages_and_metadata() {
    let dir = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(dir.path(), &metadata()).unwrap();
    log_rows(&mut logger, 1..=8);
    logger.finish().unwrap();
    let mcap = read_mcap(&dir.path().join(METRICS_MCAP));

    let channel = |schema: &str| (schema.to_string(), "jsonschema".into(), "json".into());
    assert_eq!(
        mcap.channels,
        BTreeMap::from([
            (LOSSES_TOPIC.to_string(), channel("coordigraph.TrainLosses")),
            (CHARTS_TOPIC.to_string(), channel("coordigraph.TrainCharts")),
            (EVAL_TOPIC.to_string(), channel("coordigraph.Eval")),
        ])
    );
    let on = |topic: &str| {
        mcap.messages
            .iter()
            .filter(|(t, ..)| t == topic)
            .collect::<Vec<_>>()
    };
    assert_eq!(on(LOSSES_TOPIC).len(), 8);
    assert_eq!(on(CHARTS_TOPIC).len(), 8);
    // Evaluations ran at iterations 4 and 8 only.
    let evals = on(EVAL_TOPIC);
    assert_eq!(evals.len(), 2);
    assert_eq!(evals[1].1, 1, "sequence numbers count per channel");
    assert_eq!(evals[1].2, time(8));
    assert_eq!(
        evals[0].3,
        serde_json::json!({
            "iteration": 4, "global_step": 8192,
            "eval_return_mean": 816.3, "eval_return_std": 12.5, "eval_episodes": 10.0,
        })
    );
    let losses = &on(LOSSES_TOPIC)[0].3;
    assert_eq!(losses["grad_norm"], serde_json::json!(1e300));
    assert!(losses.get("episodic_return").is_none());
    let charts = on(CHARTS_TOPIC);
    assert!(
        charts[0].3.get("episodic_return").is_none(),
        "no episode ended in iteration 1"
    );
    assert_eq!(charts[1].3["episodic_length"], serde_json::json!(230.0));

    assert_eq!(mcap.metadata["config"]["json"], metadata().config_json);
    assert_eq!(mcap.metadata["config"]["env.name"], "hopper");
    assert_eq!(mcap.metadata["config"]["run.seed"], "3");
    assert_eq!(mcap.metadata["build"]["git_commit"], "abc123");
}

#[test]
fn a_resumed_run_has_the_same_metrics_as_an_uninterrupted_one() {
    let whole = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(whole.path(), &metadata()).unwrap();
    log_rows(&mut logger, 1..=10);
    logger.finish().unwrap();

    // Killed after logging iteration 7 (and half of iteration 8's row); the last checkpoint is iteration 5's.
    let resumed = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::create(resumed.path(), &metadata()).unwrap();
    log_rows(&mut logger, 1..=7);
    drop(logger);
    let mut torn = fs::OpenOptions::new()
        .append(true)
        .open(resumed.path().join(METRICS_CSV))
        .unwrap();
    std::io::Write::write_all(&mut torn, b"8,16384,-0.08,0.09").unwrap();
    drop(torn);

    let mut logger = MetricsLogger::resume(resumed.path(), 5, &metadata()).unwrap();
    assert_eq!((logger.rows(), logger.last_iteration()), (5, Some(5)));
    let kept = read_metrics_csv(resumed.path().join(METRICS_CSV)).unwrap();
    assert_eq!(kept, (1..=5).map(row).collect::<Vec<_>>());
    // Later rows are logged at other wall-clock times; metrics.csv must not care.
    for iteration in 6..=10 {
        logger
            .log_at(&row(iteration), time(iteration) + 42)
            .unwrap();
    }
    logger.finish().unwrap();

    assert_eq!(
        fs::read(resumed.path().join(METRICS_CSV)).unwrap(),
        fs::read(whole.path().join(METRICS_CSV)).unwrap()
    );
    let timing = fs::read_to_string(resumed.path().join(TIMING_CSV)).unwrap();
    assert_eq!(timing.lines().count(), 11);

    let (a, b) = (
        read_mcap(&whole.path().join(METRICS_MCAP)),
        read_mcap(&resumed.path().join(METRICS_MCAP)),
    );
    assert_eq!(a.channels, b.channels);
    assert_eq!(a.metadata, b.metadata);
    let content = |mcap: &McapContents| {
        mcap.messages
            .iter()
            .map(|(topic, sequence, _, json)| (topic.clone(), *sequence, json.clone()))
            .collect::<Vec<_>>()
    };
    assert_eq!(content(&a), content(&b));
    // Rows kept on resume keep their recorded times.
    let times: Vec<u64> = b.messages.iter().map(|message| message.2).collect();
    assert_eq!(times[0], time(1));
    assert_eq!(*times.last().unwrap(), time(10) + 42);
}

#[test]
fn resuming_before_any_row_or_file_starts_empty() {
    let dir = tempfile::tempdir().unwrap();
    let mut logger = MetricsLogger::resume(dir.path(), 0, &metadata()).unwrap();
    assert_eq!((logger.rows(), logger.last_iteration()), (0, None));
    log_rows(&mut logger, 1..=2);
    drop(logger);
    let logger = MetricsLogger::resume(dir.path(), 0, &metadata()).unwrap();
    assert_eq!(logger.rows(), 0);
    logger.finish().unwrap();
    assert_eq!(fs::read(dir.path().join(METRICS_CSV)).unwrap(), b"");
    assert_eq!(fs::read(dir.path().join(TIMING_CSV)).unwrap(), b"");
    assert!(read_mcap(&dir.path().join(METRICS_MCAP))
        .messages
        .is_empty());
}
