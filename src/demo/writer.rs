//! [`DemoWriter`]: one MCAP file per demonstration, written to `NAME.mcap.partial` and renamed
//! to `NAME.mcap` when finalised — by [`DemoWriter::finish`], or by the drop guard when the
//! writer goes out of scope unfinished (quit, `?` early return, panic), so every completed
//! or interrupted-but-unwound demonstration stays readable. Only a process killed without
//! unwinding (SIGKILL, an unhandled SIGINT, abort) leaves the `.partial` of the demo under
//! way; [`super::read_dir`] reports and skips it.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};

use crate::anatomy::Anatomy;

use super::action_set::ACTION_SET_ID;
use super::model::{DemoMeta, DemoStep, DemoSummary};
use super::scene::{self, Time};
use super::{
    DemoError, FORMAT, METADATA_NAME, SCHEMA_META, SCHEMA_SCENE, SCHEMA_STEP, SCHEMA_SUMMARY,
    TOPIC_META, TOPIC_SCENE, TOPIC_STEP, TOPIC_SUMMARY,
};

/// Suffix of a demonstration being written.
pub const PARTIAL_SUFFIX: &str = ".partial";

struct Channels {
    meta: u16,
    step: u16,
    summary: u16,
    scene: u16,
}

/// Writes one demonstration. See the module docs for the file lifecycle.
///
/// Log times are the demonstration's **simulated** time in ns: `/demo/meta` and the static
/// `/scene` at 0, step `k` at `time_s = k / control_hz`, `/demo/summary` at the last step's
/// time. (Wall-clock start is in `DemoMeta::started_at`.) So the same demonstration gives the
/// same message times on any machine.
pub struct DemoWriter {
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    channels: Channels,
    partial: PathBuf,
    final_path: PathBuf,
    meta: DemoMeta,
    diameters_mm: [f64; 2],
    sequence: u32,
    steps: usize,
    last_time_ns: u64,
    last_success: bool,
    last_time_s: f64,
}

/// The file stem for a demonstration: `{branch}-t{index:02}-{demonstrator}-{YYYYMMDDTHHMMSSZ}`
/// (e.g. `lica-t03-human-20240501T120000Z`), restricted to `[A-Za-z0-9._-]`.
/// [`DemoWriter::create`] appends `-2`, `-3`, … when the name is taken.
pub fn demo_file_stem(meta: &DemoMeta) -> String {
    let stamp: String = meta
        .started_at
        .chars()
        .filter(|c| *c != '-' && *c != ':')
        .collect();
    let raw = format!(
        "{}-t{:02}-{}-{}",
        meta.branch, meta.target_index, meta.demonstrator, stamp
    );
    raw.chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '.' || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect()
}

fn with_suffix(dir: &Path, stem: &str, n: usize) -> PathBuf {
    if n <= 1 {
        dir.join(format!("{stem}.mcap"))
    } else {
        dir.join(format!("{stem}-{n}.mcap"))
    }
}

fn partial_of(final_path: &Path) -> PathBuf {
    let mut s = final_path.as_os_str().to_owned();
    s.push(PARTIAL_SUFFIX);
    PathBuf::from(s)
}

fn io<'a>(path: &'a Path, action: &'static str) -> impl FnOnce(std::io::Error) -> DemoError + 'a {
    move |source| DemoError::Io {
        path: path.to_path_buf(),
        action,
        source,
    }
}

fn invalid(path: &Path, field: impl Into<String>, cause: impl Into<String>) -> DemoError {
    DemoError::Invalid {
        path: path.to_path_buf(),
        field: field.into(),
        cause: cause.into(),
    }
}

fn check_finite(
    path: &Path,
    field: &str,
    values: impl IntoIterator<Item = f64>,
) -> Result<(), DemoError> {
    for (i, v) in values.into_iter().enumerate() {
        if !v.is_finite() {
            return Err(invalid(
                path,
                field,
                format!("value {i} is {v} (must be finite)"),
            ));
        }
    }
    Ok(())
}

fn diameter(device: &serde_json::Value) -> f64 {
    device
        .get("outer_diameter_mm")
        .and_then(|v| v.as_f64())
        .filter(|d| d.is_finite() && *d > 0.0)
        .unwrap_or(1.0)
}

fn seconds_to_ns(t: f64) -> u64 {
    (t * 1e9).round().clamp(0.0, u64::MAX as f64) as u64
}

impl DemoWriter {
    /// Starts a demonstration in `dir` (created if missing): picks a free name from
    /// [`demo_file_stem`], creates `NAME.mcap.partial`, and writes the schemas, the
    /// `mtnav.demo` metadata record, the `/demo/meta` message and the static `/scene` (the
    /// anatomy's centreline tree and the target).
    pub fn create(dir: &Path, meta: DemoMeta, anatomy: &Anatomy) -> Result<DemoWriter, DemoError> {
        std::fs::create_dir_all(dir).map_err(io(dir, "cannot create directory"))?;
        let stem = demo_file_stem(&meta);
        let mut n = 1;
        let (final_path, partial, file) = loop {
            let final_path = with_suffix(dir, &stem, n);
            let partial = partial_of(&final_path);
            if !final_path.exists() {
                match File::create_new(&partial) {
                    Ok(f) => break (final_path, partial, f),
                    Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                    Err(e) => return Err(io(&partial, "cannot create")(e)),
                }
            }
            n += 1;
        };
        Self::start(final_path, partial, file, meta, anatomy)
    }

    /// Like [`DemoWriter::create`] with an explicit final path (`…/name.mcap`); fails if that
    /// file or its `.partial` exists.
    pub fn create_at(
        path: &Path,
        meta: DemoMeta,
        anatomy: &Anatomy,
    ) -> Result<DemoWriter, DemoError> {
        if path.exists() {
            return Err(DemoError::Io {
                path: path.to_path_buf(),
                action: "cannot create",
                source: std::io::Error::from(std::io::ErrorKind::AlreadyExists),
            });
        }
        if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(parent).map_err(io(parent, "cannot create directory"))?;
        }
        let partial = partial_of(path);
        let file = File::create_new(&partial).map_err(io(&partial, "cannot create"))?;
        Self::start(path.to_path_buf(), partial, file, meta, anatomy)
    }

    fn start(
        final_path: PathBuf,
        partial: PathBuf,
        file: File,
        meta: DemoMeta,
        anatomy: &Anatomy,
    ) -> Result<DemoWriter, DemoError> {
        let result = Self::start_inner(&final_path, &partial, file, meta, anatomy);
        if result.is_err() {
            // Nothing worth keeping was written yet.
            let _ = std::fs::remove_file(&partial);
        }
        result
    }

    fn start_inner(
        final_path: &Path,
        partial: &Path,
        file: File,
        meta: DemoMeta,
        anatomy: &Anatomy,
    ) -> Result<DemoWriter, DemoError> {
        if meta.action_set != ACTION_SET_ID {
            return Err(DemoError::ActionSet {
                path: partial.to_path_buf(),
                found: meta.action_set.clone(),
                expected: ACTION_SET_ID.to_string(),
            });
        }
        if !(meta.control_hz.is_finite() && meta.control_hz > 0.0) {
            return Err(invalid(
                partial,
                "meta.control_hz",
                format!("{} (must be > 0)", meta.control_hz),
            ));
        }
        check_finite(partial, "meta.target_mm", meta.target_mm)?;
        let mw = |source| DemoError::McapWrite {
            path: partial.to_path_buf(),
            source,
        };
        let options = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(format!(
                "mtnav/{} {}",
                env!("CARGO_PKG_VERSION"),
                mcap::LIBRARY_IDENTIFIER
            ))
            // Demonstrations are small; no zstd worker threads on a shared machine.
            .compression_threads(0);
        let mut w = options.create(BufWriter::new(file)).map_err(mw)?;
        let js = "jsonschema";
        let none = BTreeMap::new();
        let s_meta = w
            .add_schema(SCHEMA_META.0, js, SCHEMA_META.1.as_bytes())
            .map_err(mw)?;
        let s_step = w
            .add_schema(SCHEMA_STEP.0, js, SCHEMA_STEP.1.as_bytes())
            .map_err(mw)?;
        let s_summary = w
            .add_schema(SCHEMA_SUMMARY.0, js, SCHEMA_SUMMARY.1.as_bytes())
            .map_err(mw)?;
        let s_scene = w
            .add_schema(SCHEMA_SCENE.0, js, SCHEMA_SCENE.1.as_bytes())
            .map_err(mw)?;
        let channels = Channels {
            meta: w
                .add_channel(s_meta, TOPIC_META, "json", &none)
                .map_err(mw)?,
            step: w
                .add_channel(s_step, TOPIC_STEP, "json", &none)
                .map_err(mw)?,
            summary: w
                .add_channel(s_summary, TOPIC_SUMMARY, "json", &none)
                .map_err(mw)?,
            scene: w
                .add_channel(s_scene, TOPIC_SCENE, "json", &none)
                .map_err(mw)?,
        };
        let meta_json = serde_json::to_string(&meta).map_err(|source| DemoError::Json {
            path: partial.to_path_buf(),
            what: "meta".into(),
            source,
        })?;
        let mut record = BTreeMap::new();
        record.insert("format".to_string(), FORMAT.to_string());
        record.insert("action_set".to_string(), meta.action_set.clone());
        record.insert("mtnav_version".to_string(), meta.mtnav_version.clone());
        record.insert("meta".to_string(), meta_json.clone());
        w.write_metadata(&Metadata {
            name: METADATA_NAME.to_string(),
            metadata: record,
        })
        .map_err(mw)?;
        let diameters_mm = [diameter(&meta.guidewire), diameter(&meta.catheter)];
        let mut dw = DemoWriter {
            mcap: Some(w),
            channels,
            partial: partial.to_path_buf(),
            final_path: final_path.to_path_buf(),
            meta,
            diameters_mm,
            sequence: 0,
            steps: 0,
            last_time_ns: 0,
            last_success: false,
            last_time_s: 0.0,
        };
        dw.write(dw.channels.meta, 0, meta_json.as_bytes())?;
        let scene = scene::static_scene(anatomy, &dw.meta.target_mm, Time::default());
        dw.write_json(dw.channels.scene, 0, &scene, "static scene")?;
        Ok(dw)
    }

    /// The name the file gets when finalised (`….mcap`).
    pub fn final_path(&self) -> &Path {
        &self.final_path
    }

    /// The file being written (`….mcap.partial`).
    pub fn partial_path(&self) -> &Path {
        &self.partial
    }

    /// Steps written so far.
    pub fn steps_written(&self) -> usize {
        self.steps
    }

    pub fn meta(&self) -> &DemoMeta {
        &self.meta
    }

    fn write(&mut self, channel_id: u16, log_time: u64, data: &[u8]) -> Result<(), DemoError> {
        let Some(w) = self.mcap.as_mut() else {
            return Err(invalid(&self.partial, "writer", "already finalised"));
        };
        self.sequence = self.sequence.wrapping_add(1);
        w.write_to_known_channel(
            &MessageHeader {
                channel_id,
                sequence: self.sequence,
                log_time,
                publish_time: log_time,
            },
            data,
        )
        .map_err(|source| DemoError::McapWrite {
            path: self.partial.clone(),
            source,
        })
    }

    fn write_json<T: serde::Serialize>(
        &mut self,
        channel_id: u16,
        log_time: u64,
        value: &T,
        what: &str,
    ) -> Result<(), DemoError> {
        let data = serde_json::to_vec(value).map_err(|source| DemoError::Json {
            path: self.partial.clone(),
            what: what.to_string(),
            source,
        })?;
        self.write(channel_id, log_time, &data)
    }

    /// Appends one control step (`/demo/step`) and the devices' line strips (`/scene`).
    ///
    /// Checked, so a bad step is an error rather than an unreadable file: `step.step` must be
    /// `steps_written() + 1`, `time_s` finite, ≥ 0 and not decreasing, every number finite
    /// (JSON has no NaN), and `obs`/`next_obs` of length `meta.obs_layout.dim`.
    pub fn write_step(&mut self, step: &DemoStep) -> Result<(), DemoError> {
        let p = self.partial.clone();
        let p = p.as_path();
        if step.step != self.steps + 1 {
            return Err(invalid(
                p,
                "step.step",
                format!(
                    "{} (expected {}: steps are numbered 1, 2, … in order)",
                    step.step,
                    self.steps + 1
                ),
            ));
        }
        let field = |name: &str| format!("step {}: {name}", step.step);
        if !(step.time_s.is_finite() && step.time_s >= 0.0) {
            return Err(invalid(
                p,
                field("time_s"),
                format!("{} (must be finite and ≥ 0)", step.time_s),
            ));
        }
        let t_ns = seconds_to_ns(step.time_s);
        if t_ns < self.last_time_ns {
            return Err(invalid(
                p,
                field("time_s"),
                format!(
                    "{} s is before the previous step ({} s)",
                    step.time_s, self.last_time_s
                ),
            ));
        }
        let dim = self.meta.obs_layout.dim;
        for (name, obs) in [("obs", &step.obs), ("next_obs", &step.next_obs)] {
            if obs.len() != dim {
                return Err(invalid(
                    p,
                    field(name),
                    format!("{} values, the layout has {dim}", obs.len()),
                ));
            }
            check_finite(p, &field(name), obs.iter().map(|&v| v as f64))?;
        }
        check_finite(p, &field("action"), step.action)?;
        check_finite(
            p,
            &field("guidewire_nodes"),
            step.guidewire_nodes.iter().flatten().copied(),
        )?;
        check_finite(
            p,
            &field("catheter_nodes"),
            step.catheter_nodes.iter().flatten().copied(),
        )?;
        check_finite(p, &field("target_mm"), step.target_mm)?;
        check_finite(p, &field("target_2d"), step.target_2d)?;
        check_finite(p, &field("reward"), [step.reward])?;
        for (k, v) in &step.reward_components {
            check_finite(p, &field(&format!("reward_components.{k}")), [*v])?;
        }
        self.write_json(self.channels.step, t_ns, step, "step")?;
        let scene = scene::devices_scene(
            &step.guidewire_nodes,
            &step.catheter_nodes,
            self.diameters_mm,
            Time::from_ns(t_ns),
        );
        self.write_json(self.channels.scene, t_ns, &scene, "device scene")?;
        self.steps += 1;
        self.last_time_ns = t_ns;
        self.last_time_s = step.time_s;
        self.last_success = step.success;
        Ok(())
    }

    /// Writes the summary (`/demo/summary`), finalises the MCAP file, syncs it and renames it
    /// to its final name, which it returns. `summary.steps` must equal the steps written. If
    /// this fails, the drop guard still finalises the file with a summary of its own.
    pub fn finish(mut self, summary: DemoSummary) -> Result<PathBuf, DemoError> {
        if summary.steps != self.steps {
            return Err(invalid(
                &self.partial,
                "summary.steps",
                format!("{} but {} steps were written", summary.steps, self.steps),
            ));
        }
        let nums = [
            Some(summary.procedure_time_s),
            summary.path_ratio,
            summary.max_contact_force_n,
        ];
        check_finite(&self.partial, "summary", nums.into_iter().flatten())?;
        self.finalise(&summary)
    }

    /// Finalises the file as the drop guard does, with a summary made from the steps written
    /// (`complete = false`, the given `end_reason`, e.g. `"quit"`), and returns the final path:
    /// the explicit form of the drop guard, for callers that want to report errors.
    pub fn finish_incomplete(mut self, end_reason: &str) -> Result<PathBuf, DemoError> {
        let summary = self.auto_summary(end_reason);
        self.finalise(&summary)
    }

    /// Abandons the demonstration: closes and deletes the file.
    pub fn discard(mut self) -> Result<(), DemoError> {
        if let Some(w) = self.mcap.take() {
            drop(w.into_inner());
        }
        std::fs::remove_file(&self.partial).map_err(io(&self.partial, "cannot delete"))
    }

    fn auto_summary(&self, end_reason: &str) -> DemoSummary {
        DemoSummary {
            steps: self.steps,
            success: self.last_success,
            procedure_time_s: self.last_time_s,
            path_ratio: None,
            max_contact_force_n: None,
            end_reason: end_reason.to_string(),
            complete: false,
        }
    }

    fn finalise(&mut self, summary: &DemoSummary) -> Result<PathBuf, DemoError> {
        self.write_json(self.channels.summary, self.last_time_ns, summary, "summary")?;
        let Some(mut w) = self.mcap.take() else {
            return Err(invalid(&self.partial, "writer", "already finalised"));
        };
        let mw = |source| DemoError::McapWrite {
            path: self.partial.clone(),
            source,
        };
        w.finish().map_err(mw)?;
        let file = w
            .into_inner()
            .into_inner()
            .map_err(|e| io(&self.partial, "cannot write")(e.into_error()))?;
        file.sync_all().map_err(io(&self.partial, "cannot sync"))?;
        drop(file);
        // Never clobber a finished demonstration that appeared under our name meanwhile.
        if self.final_path.exists() {
            let dir = self.final_path.parent().unwrap_or(Path::new("."));
            let stem = self
                .final_path
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| "demo".into());
            let mut n = 2;
            while with_suffix(dir, &stem, n).exists() {
                n += 1;
            }
            self.final_path = with_suffix(dir, &stem, n);
        }
        std::fs::rename(&self.partial, &self.final_path)
            .map_err(io(&self.partial, "cannot rename"))?;
        if let Some(dir) = self
            .final_path
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
        {
            // Persist the rename (best effort).
            if let Ok(d) = File::open(dir) {
                let _ = d.sync_all();
            }
        }
        Ok(self.final_path.clone())
    }
}

/// The drop guard: a writer dropped without [`DemoWriter::finish`] or
/// [`DemoWriter::discard`] (quit, early return, panic unwinding) finalises its file with the
/// steps written so far and a summary with `complete = false`, `end_reason = "interrupted"`,
/// and renames it to its final name. Errors are ignored (there is no one to report them to);
/// then the `.partial` file stays.
impl Drop for DemoWriter {
    fn drop(&mut self) {
        if self.mcap.is_some() {
            let summary = self.auto_summary("interrupted");
            let _ = self.finalise(&summary);
        }
    }
}
