//! Reading demonstrations back ([`read_demo`], [`read_dir`]) and the `demos ls` row
//! ([`summary_row`]). Every failure is a [`DemoError`] naming the file; nothing panics on a
//! damaged file.

use std::path::{Path, PathBuf};

use mcap::records::Record;

use crate::anatomy::Split;

use super::action_set::ACTION_SET_ID;
use super::model::{Demo, DemoMeta, DemoStep, DemoSummary, Demonstrator};
use super::writer::PARTIAL_SUFFIX;
use super::{
    DemoError, FORMAT, METADATA_NAME, SCHEMA_META, SCHEMA_SCENE, SCHEMA_STEP, SCHEMA_SUMMARY,
    TOPIC_META, TOPIC_SCENE, TOPIC_STEP, TOPIC_SUMMARY,
};

/// The schema name each known topic must have.
const EXPECTED: [(&str, &str); 4] = [
    (TOPIC_META, SCHEMA_META.0),
    (TOPIC_STEP, SCHEMA_STEP.0),
    (TOPIC_SUMMARY, SCHEMA_SUMMARY.0),
    (TOPIC_SCENE, SCHEMA_SCENE.0),
];

/// Checks a known topic's schema name and encodings (other topics are allowed and ignored).
fn check_channel(
    path: &Path,
    topic: &str,
    schema: Option<&(String, String)>,
    message_encoding: &str,
) -> Result<(), DemoError> {
    let Some(&(_, want)) = EXPECTED.iter().find(|(t, _)| *t == topic) else {
        return Ok(());
    };
    let wrong = |expected: String, found: String| DemoError::WrongSchema {
        path: path.to_path_buf(),
        topic: topic.to_string(),
        expected,
        found,
    };
    let Some((name, encoding)) = schema else {
        return Err(wrong(format!("schema `{want}`"), "no schema".into()));
    };
    if name != want {
        return Err(wrong(
            format!("schema `{want}`"),
            format!("schema `{name}`"),
        ));
    }
    if encoding != "jsonschema" {
        return Err(wrong(
            "schema encoding `jsonschema`".into(),
            format!("`{encoding}`"),
        ));
    }
    if message_encoding != "json" {
        return Err(wrong(
            "message encoding `json`".into(),
            format!("`{message_encoding}`"),
        ));
    }
    Ok(())
}

/// Largest record (or decompressed chunk) accepted (bytes). A demonstration's largest record
/// is a ~1 MiB chunk; a corrupt length field beyond this is an error, not a huge allocation.
const RECORD_LENGTH_LIMIT: usize = 64 << 20;

/// What one pass over the MCAP records found.
#[derive(Default)]
struct Raw {
    metadata: Option<std::collections::BTreeMap<String, String>>,
    /// (topic, message bytes) in file order.
    messages: Vec<(String, Vec<u8>)>,
    topics: std::collections::BTreeSet<String>,
}

/// One strict pass over every record: magics, lengths (bounded), chunk CRCs (checked before
/// any record of the chunk is used), data and summary section CRCs, channels' schemas.
fn scan(path: &Path, bytes: &[u8]) -> Result<Raw, DemoError> {
    use std::collections::HashMap;
    use std::io::Read;

    use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

    let mcap_err = |source| DemoError::Mcap {
        path: path.to_path_buf(),
        source,
    };
    let options = LinearReaderOptions::default()
        .with_prevalidate_chunk_crcs(true)
        .with_validate_chunk_crcs(true)
        .with_validate_data_section_crc(true)
        .with_validate_summary_section_crc(true)
        .with_check_finishes_after_end_magic(true)
        .with_record_length_limit(RECORD_LENGTH_LIMIT);
    let mut reader = LinearReader::new_with_options(options);
    let mut input = bytes;
    let mut schemas: HashMap<u16, (String, String)> = HashMap::new();
    let mut channels: HashMap<u16, String> = HashMap::new();
    let mut raw = Raw::default();
    let mut saw_footer = false;
    while let Some(event) = reader.next_event() {
        match event.map_err(mcap_err)? {
            LinearReadEvent::ReadRequest(need) => {
                let n = input.read(reader.insert(need)).unwrap_or(0);
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                match mcap::parse_record(opcode, data).map_err(mcap_err)? {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, (header.name, header.encoding));
                    }
                    Record::Channel(c) => {
                        let schema = if c.schema_id == 0 {
                            None
                        } else {
                            Some(schemas.get(&c.schema_id).ok_or_else(|| {
                                mcap_err(mcap::McapError::UnknownSchema(
                                    c.topic.clone(),
                                    c.schema_id,
                                ))
                            })?)
                        };
                        check_channel(path, &c.topic, schema, &c.message_encoding)?;
                        raw.topics.insert(c.topic.clone());
                        channels.insert(c.id, c.topic);
                    }
                    Record::Message { header, data } => {
                        let topic = channels.get(&header.channel_id).ok_or_else(|| {
                            mcap_err(mcap::McapError::UnknownChannel(
                                header.sequence,
                                header.channel_id,
                            ))
                        })?;
                        raw.messages.push((topic.clone(), data.into_owned()));
                    }
                    // The first `mtnav.demo` record counts.
                    Record::Metadata(m) if m.name == METADATA_NAME && raw.metadata.is_none() => {
                        raw.metadata = Some(m.metadata);
                    }
                    Record::Footer(_) => saw_footer = true,
                    _ => {}
                }
            }
        }
    }
    if !saw_footer {
        return Err(mcap_err(mcap::McapError::UnexpectedEof));
    }
    Ok(raw)
}

fn parse<T: serde::de::DeserializeOwned>(
    path: &Path,
    what: String,
    data: &[u8],
) -> Result<T, DemoError> {
    serde_json::from_slice(data).map_err(|source| DemoError::Json {
        path: path.to_path_buf(),
        what,
        source,
    })
}

fn invalid(path: &Path, field: impl Into<String>, cause: impl Into<String>) -> DemoError {
    DemoError::Invalid {
        path: path.to_path_buf(),
        field: field.into(),
        cause: cause.into(),
    }
}

/// Reads one demonstration.
///
/// Errors (each naming `path`): `*.mcap.partial` → [`DemoError::Partial`]; unreadable →
/// `Io`; truncated, corrupt or not MCAP → `Mcap`; no `mtnav.demo` metadata record or key →
/// `MissingMetadata`; another format or action set → `Format` / `ActionSet`; a known topic
/// with another schema name or encoding → `WrongSchema`; no `/demo/summary` (or no
/// `/demo/step` while the summary counts steps) → `MissingTopic`; a message that does not
/// parse → `Json`; steps out of order, observations of the wrong length, or a summary whose
/// step count disagrees → `Invalid`.
pub fn read_demo(path: &Path) -> Result<Demo, DemoError> {
    if is_partial(path) {
        return Err(DemoError::Partial {
            path: path.to_path_buf(),
        });
    }
    let bytes = std::fs::read(path).map_err(|source| DemoError::Io {
        path: path.to_path_buf(),
        action: "cannot read",
        source,
    })?;
    // Both magics and the footer first: the usual truncation is reported before anything else.
    mcap::read::footer(&bytes).map_err(|source| DemoError::Mcap {
        path: path.to_path_buf(),
        source,
    })?;
    // The parser is not ours: a panic in it on a damaged file becomes an error too.
    let raw = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| scan(path, &bytes)))
        .map_err(|_| DemoError::Invalid {
            path: path.to_path_buf(),
            field: "MCAP".into(),
            cause: "the MCAP parser failed on this file (corrupt)".into(),
        })??;

    let Some(record) = raw.metadata else {
        return Err(DemoError::MissingMetadata {
            path: path.to_path_buf(),
            what: format!("no `{METADATA_NAME}` metadata record"),
        });
    };
    let key = |k: &str| {
        record.get(k).ok_or_else(|| DemoError::MissingMetadata {
            path: path.to_path_buf(),
            what: format!("`{METADATA_NAME}` record has no key `{k}`"),
        })
    };
    let format = key("format")?;
    if format != FORMAT {
        return Err(DemoError::Format {
            path: path.to_path_buf(),
            found: format.clone(),
            expected: FORMAT.to_string(),
        });
    }
    let meta: DemoMeta = parse(
        path,
        format!("metadata `{METADATA_NAME}.meta`"),
        key("meta")?.as_bytes(),
    )?;
    if meta.action_set != ACTION_SET_ID {
        return Err(DemoError::ActionSet {
            path: path.to_path_buf(),
            found: meta.action_set.clone(),
            expected: ACTION_SET_ID.to_string(),
        });
    }

    let mut steps: Vec<DemoStep> = Vec::new();
    let mut demo_summary: Option<DemoSummary> = None;
    let saw_step_topic = raw.topics.contains(TOPIC_STEP);
    for (topic, data) in &raw.messages {
        match topic.as_str() {
            TOPIC_STEP => {
                let what = format!("{TOPIC_STEP} message {}", steps.len() + 1);
                steps.push(parse(path, what, data)?);
            }
            TOPIC_SUMMARY => {
                if demo_summary.is_some() {
                    return Err(invalid(
                        path,
                        TOPIC_SUMMARY,
                        "more than one summary message",
                    ));
                }
                demo_summary = Some(parse(path, format!("{TOPIC_SUMMARY} message"), data)?);
            }
            _ => {}
        }
    }
    let Some(summary) = demo_summary else {
        return Err(DemoError::MissingTopic {
            path: path.to_path_buf(),
            topic: TOPIC_SUMMARY.to_string(),
        });
    };
    if summary.steps > 0 && !saw_step_topic {
        return Err(DemoError::MissingTopic {
            path: path.to_path_buf(),
            topic: TOPIC_STEP.to_string(),
        });
    }
    if summary.steps != steps.len() {
        return Err(invalid(
            path,
            "summary.steps",
            format!("{} but the file has {} steps", summary.steps, steps.len()),
        ));
    }
    let dim = meta.obs_layout.dim;
    for (i, s) in steps.iter().enumerate() {
        if s.step != i + 1 {
            return Err(invalid(
                path,
                format!("{TOPIC_STEP} message {}", i + 1),
                format!("step {} out of order (expected {})", s.step, i + 1),
            ));
        }
        for (name, obs) in [("obs", &s.obs), ("next_obs", &s.next_obs)] {
            if obs.len() != dim {
                return Err(invalid(
                    path,
                    format!("step {}: {name}", s.step),
                    format!("{} values, the layout has {dim}", obs.len()),
                ));
            }
        }
    }
    Ok(Demo {
        path: path.to_path_buf(),
        meta,
        steps,
        summary,
    })
}

fn is_partial(path: &Path) -> bool {
    path.file_name()
        .is_some_and(|n| n.to_string_lossy().ends_with(PARTIAL_SUFFIX))
}

/// Reads every `*.mcap` in `dir` (not recursive), in file-name order. Files that fail are
/// returned with their error instead (the CLI prints them as warnings); `*.mcap.partial`
/// files (unfinished, their writer was killed) are reported as [`DemoError::Partial`]; other
/// files are ignored. An unreadable directory gives one `Io` entry for `dir`.
pub fn read_dir(dir: &Path) -> (Vec<Demo>, Vec<(PathBuf, DemoError)>) {
    let mut demos = Vec::new();
    let mut failures = Vec::new();
    let entries = match std::fs::read_dir(dir) {
        Ok(e) => e,
        Err(source) => {
            let e = DemoError::Io {
                path: dir.to_path_buf(),
                action: "cannot read directory",
                source,
            };
            failures.push((dir.to_path_buf(), e));
            return (demos, failures);
        }
    };
    let mut paths = Vec::new();
    for entry in entries {
        match entry {
            Ok(e) => paths.push(e.path()),
            Err(source) => failures.push((
                dir.to_path_buf(),
                DemoError::Io {
                    path: dir.to_path_buf(),
                    action: "cannot list directory",
                    source,
                },
            )),
        }
    }
    paths.sort();
    for path in paths {
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        if name.ends_with(".mcap") {
            match read_demo(&path) {
                Ok(d) => demos.push(d),
                Err(e) => failures.push((path, e)),
            }
        } else if name.ends_with(&format!(".mcap{PARTIAL_SUFFIX}")) {
            failures.push((path.clone(), DemoError::Partial { path }));
        }
    }
    (demos, failures)
}

/// One row of `mtnav demos ls`.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoRow {
    /// File name (no directory).
    pub file: String,
    pub branch: String,
    pub target_index: usize,
    pub target_split: Split,
    pub steps: usize,
    pub success: bool,
    /// Procedure time (s).
    pub procedure_time_s: f64,
    pub demonstrator: Demonstrator,
    /// `false` when finalised by the writer's drop guard.
    pub complete: bool,
}

impl DemoRow {
    /// Column headers matching [`DemoRow::cells`].
    pub const HEADERS: [&'static str; 7] = [
        "file",
        "branch",
        "target",
        "steps",
        "success",
        "procedure time (s)",
        "demonstrator",
    ];

    /// The row as text cells, e.g. `["lica-t03-….mcap", "lica", "3 (train)", "57", "yes",
    /// "7.6", "scripted"]` (an incomplete demo's success reads `"no (incomplete)"` /
    /// `"yes (incomplete)"`).
    pub fn cells(&self) -> [String; 7] {
        let split = match self.target_split {
            Split::Train => "train",
            Split::Test => "test",
        };
        let mut success = if self.success { "yes" } else { "no" }.to_string();
        if !self.complete {
            success.push_str(" (incomplete)");
        }
        [
            self.file.clone(),
            self.branch.clone(),
            format!("{} ({split})", self.target_index),
            self.steps.to_string(),
            success,
            format!("{:.1}", self.procedure_time_s),
            self.demonstrator.to_string(),
        ]
    }
}

/// The `demos ls` row of a demonstration.
pub fn summary_row(demo: &Demo) -> DemoRow {
    DemoRow {
        file: demo
            .path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| demo.path.display().to_string()),
        branch: demo.meta.branch.clone(),
        target_index: demo.meta.target_index,
        target_split: demo.meta.target_split,
        steps: demo.summary.steps,
        success: demo.summary.success,
        procedure_time_s: demo.summary.procedure_time_s,
        demonstrator: demo.meta.demonstrator,
        complete: demo.summary.complete,
    }
}
