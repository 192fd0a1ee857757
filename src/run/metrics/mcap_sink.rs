//! The metrics as an MCAP file for Foxglove: JSON messages with a JSON Schema per channel, and the run's config
//! and build as metadata records.
//!
//! Message contents depend only on the rows, so a resumed run's file differs from an uninterrupted one's only
//! in log times. Each row finishes a chunk, so a crash leaves a file readable up to the last row.

use std::collections::BTreeMap;
use std::fs::{self, File};
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde_json::{json, Map, Value};

use super::{MetricRow, MetricsError, RunMetadata, EVAL_PREFIX, LOSS_KEYS};
use crate::run::atomic_file::tmp_path;

pub const LOSSES_TOPIC: &str = "/train/losses";
pub const CHARTS_TOPIC: &str = "/train/charts";
pub const EVAL_TOPIC: &str = "/eval";

/// Which topic a metric is plotted under: losses and optimiser diagnostics, evaluation results, or the rest
/// (returns, lengths, learning rate, throughput).
pub(super) fn topic_of(key: &str) -> &'static str {
    if LOSS_KEYS.contains(&key) {
        LOSSES_TOPIC
    } else if key.starts_with(EVAL_PREFIX) {
        EVAL_TOPIC
    } else {
        CHARTS_TOPIC
    }
}

struct Channel {
    id: u16,
    keys: Vec<String>,
    sequence: u32,
}

pub(super) struct McapSink {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    /// Registered at the first row, whose keys fix every channel's fields (the logger gives every row the CSV's
    /// columns, and rebuilds the file when they widen).
    channels: Option<Vec<Channel>>,
}

impl McapSink {
    /// Starts (or replaces) the file and writes the metadata records.
    pub(super) fn create(path: &Path, metadata: &RunMetadata) -> Result<McapSink, MetricsError> {
        let file = File::create(path).map_err(MetricsError::io("create", path))?;
        let error = mcap_error(path);
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .create(BufWriter::new(file))
            .map_err(&error)?;
        for (name, text) in [
            ("config", &metadata.config_json),
            ("build", &metadata.build_json),
        ] {
            writer
                .write_metadata(&mcap::records::Metadata {
                    name: name.to_string(),
                    metadata: metadata_entries(text),
                })
                .map_err(&error)?;
        }
        writer.flush().map_err(&error)?;
        Ok(McapSink {
            path: path.to_path_buf(),
            writer,
            channels: None,
        })
    }

    /// A new file holding `rows` at their log times, written beside the file at `path` and renamed over it, so a
    /// reader (or an old writer still open on it) never sees a half-built file.
    pub(super) fn rebuild<'a>(
        path: &Path,
        metadata: &RunMetadata,
        rows: impl IntoIterator<Item = (&'a MetricRow, u64)>,
    ) -> Result<McapSink, MetricsError> {
        let tmp = tmp_path(path);
        let built = Self::create(&tmp, metadata).and_then(|mut sink| {
            for (row, log_time_ns) in rows {
                sink.write(row, log_time_ns)?;
            }
            fs::rename(&tmp, path).map_err(MetricsError::io("replace", path))?;
            sink.path = path.to_path_buf();
            Ok(sink)
        });
        if built.is_err() {
            // Best effort: the error that stopped the rebuild is the one to report.
            let _ = fs::remove_file(&tmp);
        }
        built
    }

    /// Writes the row's values to their channels; a channel gets no message when the row has none of its values.
    pub(super) fn write(&mut self, row: &MetricRow, log_time_ns: u64) -> Result<(), MetricsError> {
        let error = mcap_error(&self.path);
        if self.channels.is_none() {
            self.channels = Some(register_channels(&mut self.writer, row).map_err(&error)?);
        }
        let channels = self.channels.as_mut().expect("registered above");
        for channel in channels.iter_mut() {
            let mut fields = Map::new();
            for key in &channel.keys {
                // JSON has no NaN or infinity; such values stay in the CSV only.
                if let Some(value) = row.get(key).filter(|value| value.is_finite()) {
                    fields.insert(key.clone(), json!(value));
                }
            }
            if fields.is_empty() {
                continue;
            }
            fields.insert("iteration".into(), json!(row.iteration));
            fields.insert("global_step".into(), json!(row.global_step));
            let data = serde_json::to_vec(&Value::Object(fields)).expect("JSON always serialises");
            let header = mcap::records::MessageHeader {
                channel_id: channel.id,
                sequence: channel.sequence,
                log_time: log_time_ns,
                publish_time: log_time_ns,
            };
            self.writer
                .write_to_known_channel(&header, &data)
                .map_err(&error)?;
            channel.sequence += 1;
        }
        self.writer.flush().map_err(&error)
    }

    /// Writes the summary section and footer, which make the file indexed.
    pub(super) fn finish(&mut self) -> Result<(), MetricsError> {
        self.writer
            .finish()
            .map(|_| ())
            .map_err(mcap_error(&self.path))
    }
}

fn mcap_error(path: &Path) -> impl Fn(mcap::McapError) -> MetricsError {
    let path = path.to_path_buf();
    move |source| MetricsError::Mcap {
        path: path.clone(),
        source,
    }
}

/// One schema and channel per topic that has keys in `row`, in a fixed order.
fn register_channels(
    writer: &mut mcap::Writer<BufWriter<File>>,
    row: &MetricRow,
) -> Result<Vec<Channel>, mcap::McapError> {
    let mut channels = Vec::new();
    for (topic, schema_name) in [
        (LOSSES_TOPIC, "coordigraph.TrainLosses"),
        (CHARTS_TOPIC, "coordigraph.TrainCharts"),
        (EVAL_TOPIC, "coordigraph.Eval"),
    ] {
        let keys: Vec<String> = row
            .keys()
            .filter(|key| topic_of(key) == topic)
            .map(str::to_string)
            .collect();
        if keys.is_empty() {
            continue;
        }
        let schema =
            serde_json::to_vec(&json_schema(topic, &keys)).expect("JSON always serialises");
        let schema_id = writer.add_schema(schema_name, "jsonschema", &schema)?;
        let id = writer.add_channel(schema_id, topic, "json", &BTreeMap::new())?;
        channels.push(Channel {
            id,
            keys,
            sequence: 0,
        });
    }
    Ok(channels)
}

/// The JSON Schema Foxglove reads a channel's fields and their types from.
fn json_schema(topic: &str, keys: &[String]) -> Value {
    let mut properties = Map::new();
    properties.insert("iteration".into(), json!({"type": "integer"}));
    properties.insert("global_step".into(), json!({"type": "integer"}));
    for key in keys {
        properties.insert(key.clone(), json!({"type": "number"}));
    }
    json!({
        "title": topic,
        "type": "object",
        "properties": properties,
        "required": ["iteration", "global_step"],
    })
}

/// A metadata record's entries: the whole JSON text under `json`, plus each leaf under its dotted path (strings
/// bare, everything else as JSON) so that Foxglove's metadata panel shows individual settings.
fn metadata_entries(text: &str) -> BTreeMap<String, String> {
    let mut entries = BTreeMap::new();
    if let Ok(value) = serde_json::from_str::<Value>(text) {
        flatten("", &value, &mut entries);
    }
    entries.insert("json".into(), text.to_string());
    entries
}

fn flatten(prefix: &str, value: &Value, out: &mut BTreeMap<String, String>) {
    match value {
        Value::Object(map) if !map.is_empty() => {
            for (key, child) in map {
                let path = if prefix.is_empty() {
                    key.clone()
                } else {
                    format!("{prefix}.{key}")
                };
                flatten(&path, child, out);
            }
        }
        Value::String(text) => {
            out.insert(prefix.to_string(), text.clone());
        }
        other => {
            out.insert(prefix.to_string(), other.to_string());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_are_sorted_into_topics() {
        assert_eq!(topic_of("policy_loss"), LOSSES_TOPIC);
        assert_eq!(topic_of("grad_norm"), LOSSES_TOPIC);
        assert_eq!(topic_of("kl_penalty"), LOSSES_TOPIC);
        assert_eq!(topic_of("episodic_return"), CHARTS_TOPIC);
        assert_eq!(topic_of("steps_per_second"), CHARTS_TOPIC);
        assert_eq!(topic_of("eval_return_std"), EVAL_TOPIC);
        assert_eq!(topic_of("something_new"), CHARTS_TOPIC);
    }

    #[test]
    fn metadata_is_flattened_beside_the_whole_text() {
        let text = r#"{"env": {"name": "hopper", "settings": {}}, "ppo": {"gamma": 0.99, "target_kl": null}}"#;
        let entries = metadata_entries(text);
        assert_eq!(entries["env.name"], "hopper");
        assert_eq!(entries["env.settings"], "{}");
        assert_eq!(entries["ppo.gamma"], "0.99");
        assert_eq!(entries["ppo.target_kl"], "null");
        assert_eq!(entries["json"], text);
        assert_eq!(metadata_entries("not json").len(), 1);
    }
}
