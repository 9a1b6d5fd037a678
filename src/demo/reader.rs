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

fn check_channel(path: &Path, channel: &mcap::Channel) -> Result<(), DemoError> {
    let Some(&(_, want)) = EXPECTED.iter().find(|(t, _)| *t == channel.topic) else {
        return Ok(()); // other topics are allowed and ignored
    };
    let wrong = |expected: String, found: String| DemoError::WrongSchema {
        path: path.to_path_buf(),
        topic: channel.topic.clone(),
        expected,
        found,
    };
    let Some(schema) = channel.schema.as_ref() else {
        return Err(wrong(format!("schema `{want}`"), "no schema".into()));
    };
    if schema.name != want {
        return Err(wrong(
            format!("schema `{want}`"),
            format!("schema `{}`", schema.name),
        ));
    }
    if schema.encoding != "jsonschema" {
        return Err(wrong(
            "schema encoding `jsonschema`".into(),
            format!("`{}`", schema.encoding),
        ));
    }
    if channel.message_encoding != "json" {
        return Err(wrong(
            "message encoding `json`".into(),
            format!("`{}`", channel.message_encoding),
        ));
    }
    Ok(())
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
    let mcap_err = |source| DemoError::Mcap {
        path: path.to_path_buf(),
        source,
    };
    // Both magics and the footer: catches truncation before anything else.
    mcap::read::footer(&bytes).map_err(mcap_err)?;

    // Metadata records (outside chunks) and a full structural pass.
    let mut meta_record = None;
    for record in mcap::read::LinearReader::new(&bytes).map_err(mcap_err)? {
        if let Record::Metadata(m) = record.map_err(mcap_err)?
            && m.name == METADATA_NAME
            && meta_record.is_none()
        {
            meta_record = Some(m.metadata);
        }
    }
    let Some(record) = meta_record else {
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

    // Channels declared in the summary section, then every message.
    if let Some(summary) = mcap::read::Summary::read(&bytes).map_err(mcap_err)? {
        for channel in summary.channels.values() {
            check_channel(path, channel)?;
        }
    }
    let mut steps: Vec<DemoStep> = Vec::new();
    let mut demo_summary: Option<DemoSummary> = None;
    let mut saw_step_topic = false;
    for message in mcap::read::MessageStream::new(&bytes).map_err(mcap_err)? {
        let message = message.map_err(mcap_err)?;
        check_channel(path, &message.channel)?;
        match message.channel.topic.as_str() {
            TOPIC_STEP => {
                saw_step_topic = true;
                let what = format!("{TOPIC_STEP} message {}", steps.len() + 1);
                steps.push(parse(path, what, &message.data)?);
            }
            TOPIC_SUMMARY => {
                if demo_summary.is_some() {
                    return Err(invalid(
                        path,
                        TOPIC_SUMMARY,
                        "more than one summary message",
                    ));
                }
                demo_summary = Some(parse(
                    path,
                    format!("{TOPIC_SUMMARY} message"),
                    &message.data,
                )?);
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
