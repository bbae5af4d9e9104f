//! Corpus scale-out (docs/dataset.md, "Sharding"): `rigcal generate --shard I/N` writes shard `I` of `N` — the
//! frames whose global index `f` has `f mod N = I` — and [`merge`] joins a complete set of shards into the
//! dataset an unsharded run writes, byte for byte.
//!
//! ```text
//! SHARD/shard.json          written last: which shard, its frames, the merged dataset's manifest
//! SHARD/capture_log.json    the capture log of this shard's frames only
//! SHARD/scene_static.glb    the static scene, the same bytes in every shard (merge checks, and keeps one)
//! SHARD/frames/NNNNNN/      exactly as in the unsharded dataset (global frame ids)
//! ```
//!
//! Every frame's content depends only on (scenario, seed, global frame index), never on which shard or thread
//! made it ([`crate::seeds`]), so shards need no coordination: a Slurm array or a Kubernetes indexed Job runs
//! `generate --shard $INDEX/N` on each node, and `rigcal dataset merge` checks that the shards belong together
//! before it writes anything.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};
use std::str::FromStr;

use crate::outputs;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::{
    frame_dir_name, list_frames, read_capture_log, read_json, to_json_bytes, write_atomic,
    CaptureLog, DatasetError, Manifest, CAPTURE_LOG_FILE, FRAMES_DIR, LABELS_FILE, MANIFEST_FILE,
    STATIC_SCENE_FILE,
};
use crate::validate::Collector;

/// At most this many items (missing frames, missing shards) are named in one error; the rest are counted.
pub const MAX_LISTED: usize = 10;

/// `items` (of `total`) joined with ", ", at most [`MAX_LISTED`] of them named and the rest counted.
fn listed(items: impl Iterator<Item = String>, total: usize) -> String {
    let named: Vec<String> = items.take(MAX_LISTED).collect();
    let more = total.saturating_sub(named.len());
    if more > 0 {
        format!("{} and {more} more", named.join(", "))
    } else {
        named.join(", ")
    }
}

/// The shard manifest's file name; its presence marks a complete shard.
pub const SHARD_FILE: &str = "shard.json";
pub const SHARD_FORMAT_NAME: &str = "rigcal-dataset-shard";
pub const SHARD_FORMAT_VERSION: u32 = 1;

#[derive(Debug, Error)]
pub enum ShardError {
    /// A malformed `--shard` argument.
    #[error("shard {spec:?}: {message}")]
    Spec { spec: String, message: String },
    /// Something wrong with one shard directory.
    #[error("{path}: {message}")]
    Shard { path: PathBuf, message: String },
    /// The shards given do not form one complete set.
    #[error("{0}")]
    Set(String),
    #[error("{path}: {message}")]
    Output { path: PathBuf, message: String },
    #[error(transparent)]
    Dataset(#[from] DatasetError),
}

/// Shard `index` of `count` (0-based: `0/3`, `1/3`, `2/3`), as Slurm's `SLURM_ARRAY_TASK_ID` with
/// `--array=0-(N-1)` and Kubernetes' `JOB_COMPLETION_INDEX` number them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    pub fn new(index: usize, count: usize) -> Result<Self, ShardError> {
        let spec = || format!("{index}/{count}");
        if count == 0 {
            return Err(ShardError::Spec {
                spec: spec(),
                message: "the shard count N must be at least 1".into(),
            });
        }
        if index >= count {
            return Err(ShardError::Spec {
                spec: spec(),
                message: format!("the shard index must be in 0..{count} (0-based)"),
            });
        }
        Ok(Self { index, count })
    }

    /// Whether global frame `frame` belongs to this shard.
    pub fn contains(&self, frame: usize) -> bool {
        frame % self.count == self.index
    }

    /// The global frame indices of this shard in a dataset of `frame_count` frames, ascending (strided, so
    /// that every shard gets near and far placements alike).
    pub fn frames(&self, frame_count: usize) -> Vec<usize> {
        (self.index..frame_count).step_by(self.count).collect()
    }

    /// How many frames [`Shard::frames`] holds, computed without listing them.
    pub fn frame_len(&self, frame_count: usize) -> usize {
        if self.index >= frame_count {
            0
        } else {
            (frame_count - self.index - 1) / self.count + 1
        }
    }
}

impl fmt::Display for Shard {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

impl FromStr for Shard {
    type Err = ShardError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = |message: &str| ShardError::Spec {
            spec: s.to_string(),
            message: message.to_string(),
        };
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| bad("expected I/N, e.g. 0/3 (0-based index / shard count)"))?;
        let i: usize = i
            .trim()
            .parse()
            .map_err(|_| bad("the index I of I/N is not a non-negative integer"))?;
        let n: usize = n
            .trim()
            .parse()
            .map_err(|_| bad("the count N of I/N is not a positive integer"))?;
        Self::new(i, n).map_err(|e| match e {
            ShardError::Spec { message, .. } => bad(&message),
            other => other,
        })
    }
}

/// `SHARD/shard.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardManifest {
    /// `"rigcal-dataset-shard"`.
    pub format: String,
    pub format_version: u32,
    pub shard_index: usize,
    pub shard_count: usize,
    /// Global indices of the frames in this shard, ascending.
    pub frames: Vec<usize>,
    /// The sensors simulated (`--sensors`, or all).
    pub simulated_sensors: Vec<String>,
    /// The manifest of the whole dataset, as the unsharded run writes it.
    pub manifest: Manifest,
}

impl ShardManifest {
    pub fn shard(&self) -> Shard {
        Shard {
            index: self.shard_index,
            count: self.shard_count,
        }
    }
}

/// Writes `SHARD/shard.json` (call last: it marks the shard complete).
pub fn write_shard_manifest(dir: &Path, shard: &ShardManifest) -> Result<(), DatasetError> {
    write_atomic(&dir.join(SHARD_FILE), &to_json_bytes(shard))
}

/// What [`merge`] wrote.
#[derive(Debug, Clone)]
pub struct MergeSummary {
    pub out: PathBuf,
    pub shards: usize,
    pub frames: usize,
}

/// One shard as read and checked by [`merge`].
struct ReadShard {
    dir: PathBuf,
    meta: ShardManifest,
    log: CaptureLog,
    frame_dirs: Vec<(usize, PathBuf)>,
}

/// The two fields of `labels.json` that tie a frame to its dataset.
#[derive(Deserialize)]
struct LabelsHead {
    frame: usize,
    seed: u64,
}

fn shard_err(dir: &Path, message: impl Into<String>) -> ShardError {
    ShardError::Shard {
        path: dir.to_path_buf(),
        message: message.into(),
    }
}

/// Every problem of `shard.json` (`path`), gathered: its format, a valid `shard_index`/`shard_count`, `frames`
/// exactly the shard's share of `manifest.frame_count` (computed, never listed), `simulated_sensors` named in
/// the character set, once each, all of the rig, and the whole dataset manifest ([`Manifest::problems`]).
fn check_shard_manifest(meta: &ShardManifest, path: &Path) -> Result<Shard, ShardError> {
    let mut v = Collector::new();
    if meta.format != SHARD_FORMAT_NAME || meta.format_version != SHARD_FORMAT_VERSION {
        v.fail(
            "format",
            format!(
                "{:?} version {}: this rigcal merges {SHARD_FORMAT_NAME:?} version {SHARD_FORMAT_VERSION}",
                meta.format, meta.format_version
            ),
        );
    }
    let shard = match Shard::new(meta.shard_index, meta.shard_count) {
        Ok(s) => Some(s),
        Err(e) => {
            v.fail("shard_index", format!("with `shard_count`: {e}"));
            None
        }
    };
    // Every count of shard.json is checked against what the file itself lists before anything is derived
    // from it: `frames` (bounded by the file's size) must be exactly the shard's share of `frame_count`,
    // computed, never listed.
    let frame_count = meta.manifest.frame_count;
    if let Some(shard) = shard {
        let expected_len = shard.frame_len(frame_count);
        if meta.frames.len() != expected_len {
            v.fail(
                "frames",
                format!(
                    "lists {} frames, but shard {shard} of a {frame_count}-frame dataset \
                     (`manifest.frame_count`) holds {expected_len} (frames f with f mod {} = {})",
                    meta.frames.len(),
                    shard.count,
                    shard.index
                ),
            );
        } else if let Some((k, f, want)) = meta
            .frames
            .iter()
            .enumerate()
            // k < expected_len, so index + k·count ≤ frame_count − 1: no overflow.
            .map(|(k, &f)| (k, f, shard.index + k * shard.count))
            .find(|(_, f, want)| f != want)
        {
            v.fail(
                format!("frames[{k}]"),
                format!(
                    "is {f}, but frame {k} of shard {shard} is {want} (frames ascending, f mod {} = {})",
                    shard.count, shard.index
                ),
            );
        }
    }
    v.unique_names(
        meta.simulated_sensors.iter().map(String::as_str),
        |i| format!("simulated_sensors[{i}]"),
        "sensor name",
    );
    for (i, n) in meta.simulated_sensors.iter().enumerate() {
        if crate::validate::name_problem(n).is_none() && meta.manifest.nominal.sensor(n).is_none() {
            v.fail(
                format!("simulated_sensors[{i}]"),
                format!("{n:?} is no sensor of the manifest's nominal rig"),
            );
        }
    }
    v.extend("manifest", meta.manifest.problems());
    v.finish(path.display().to_string())
        .map_err(|p| ShardError::Dataset(DatasetError::Invalid(p)))?;
    // Gathered above: no problem means a valid shard.
    shard.ok_or_else(|| shard_err(path, "invalid shard_index/shard_count"))
}

fn read_shard(dir: &Path) -> Result<ReadShard, ShardError> {
    let meta_path = dir.join(SHARD_FILE);
    if !meta_path.exists() {
        let message = if dir.join(MANIFEST_FILE).exists() {
            "is a complete dataset, not a shard (it has manifest.json, no shard.json)".to_string()
        } else if dir.is_dir() {
            format!("is not a complete shard (no {SHARD_FILE}: an interrupted `rigcal generate --shard`?)")
        } else {
            "does not exist or is not a directory".to_string()
        };
        return Err(shard_err(dir, message));
    }
    let meta: ShardManifest = read_json(&meta_path)?;
    let shard = check_shard_manifest(&meta, &meta_path)?;
    let frame_dirs = list_frames(dir)?;
    for (id, _) in &frame_dirs {
        if !shard.contains(*id) || *id >= meta.manifest.frame_count {
            return Err(shard_err(
                dir,
                format!(
                    "holds frame {}, which is not one of shard {shard}'s frames",
                    frame_dir_name(*id)
                ),
            ));
        }
    }
    let on_disk: BTreeSet<usize> = frame_dirs.iter().map(|(i, _)| *i).collect();
    if on_disk.len() != meta.frames.len() {
        // Every directory on disk is one of the shard's frames (checked above), so the listed ones that are
        // not on disk are exactly the difference.
        let total = meta.frames.len() - on_disk.len();
        let missing = meta
            .frames
            .iter()
            .filter(|f| !on_disk.contains(f))
            .map(|f| frame_dir_name(*f));
        return Err(shard_err(
            dir,
            format!(
                "frame directories missing ({total} of the {} that {SHARD_FILE} lists): {}",
                meta.frames.len(),
                listed(missing, total)
            ),
        ));
    }
    let log = read_capture_log(&dir.join(CAPTURE_LOG_FILE), &meta.manifest.nominal)?;
    let logged = log.frames.iter().map(|f| f.frame);
    if logged.clone().ne(meta.frames.iter().copied()) {
        let first = logged
            .clone()
            .zip(meta.frames.iter())
            .position(|(a, b)| a != *b)
            .map_or_else(
                || "".to_string(),
                |k| {
                    format!(
                        "; first difference at entry {k}: logged {}, held {}",
                        log.frames[k].frame, meta.frames[k]
                    )
                },
            );
        return Err(shard_err(
            &dir.join(CAPTURE_LOG_FILE),
            format!(
                "field `frames`: logs {} frames, but the shard holds {} (its {SHARD_FILE}'s `frames`){first}",
                log.frames.len(),
                meta.frames.len()
            ),
        ));
    }
    for (id, fdir) in &frame_dirs {
        let labels_path = fdir.join(LABELS_FILE);
        let head: LabelsHead = read_json(&labels_path)?;
        if head.frame != *id {
            return Err(shard_err(
                &labels_path,
                format!(
                    "is frame {}'s label, found in directory {}",
                    head.frame,
                    frame_dir_name(*id)
                ),
            ));
        }
        if let Some(seed) = meta.manifest.seed {
            if head.seed != crate::seeds::frame_seed(seed, *id) {
                return Err(shard_err(
                    &labels_path,
                    format!("was not generated with seed {seed} (the shard manifest's seed)"),
                ));
            }
        }
    }
    Ok(ReadShard {
        dir: dir.to_path_buf(),
        meta,
        log,
        frame_dirs,
    })
}

/// Names the first difference between two shards' dataset manifests.
fn manifest_difference(a: &Manifest, b: &Manifest) -> String {
    let scenario = |m: &Manifest| m.scenario.as_ref().map(|s| s.name.clone());
    let seed = |m: &Manifest| m.seed.map_or_else(|| "none".to_string(), |s| s.to_string());
    if a.seed != b.seed {
        format!("seed {} vs {}", seed(a), seed(b))
    } else if scenario(a) != scenario(b) {
        format!("scenario {:?} vs {:?}", scenario(a), scenario(b))
    } else if a.ideal != b.ideal {
        format!("--ideal {} vs {}", a.ideal, b.ideal)
    } else if a.frame_count != b.frame_count {
        format!("{} vs {} frames", a.frame_count, b.frame_count)
    } else if a.rigcal_version != b.rigcal_version {
        format!("rigcal {} vs {}", a.rigcal_version, b.rigcal_version)
    } else if a.scenario != b.scenario {
        "scenarios of the same name with different contents".into()
    } else {
        "different manifests (nominal or ground-truth rig)".into()
    }
}

/// Checks that `shards` are all shards of one run (same scenario, seed, options and shard count, every index
/// present once) and that each is complete; then writes the joined dataset to `out`, which must not exist or
/// be an empty directory. The result is byte for byte what an unsharded `generate` writes. Nothing is written
/// before every check has passed, and on error nothing is left at `out`.
pub fn merge(shards: &[PathBuf], out: &Path) -> Result<MergeSummary, ShardError> {
    if shards.is_empty() {
        return Err(ShardError::Set("no shard directories given".into()));
    }
    let out_err = |message: String| ShardError::Output {
        path: out.to_path_buf(),
        message,
    };
    let inputs: Vec<outputs::Input> = shards
        .iter()
        .map(|d| outputs::Input::tree(d, "shard"))
        .collect();
    outputs::check_dir_output(out, &inputs).map_err(|e| ShardError::Set(e.to_string()))?;
    if out.exists() {
        let empty = out.is_dir()
            && std::fs::read_dir(out)
                .map_err(|e| out_err(e.to_string()))?
                .next()
                .is_none();
        if !empty {
            return Err(out_err(
                "already exists and is not an empty directory; merge into a new directory".into(),
            ));
        }
    }
    let read: Vec<ReadShard> = shards
        .iter()
        .map(|d| read_shard(d))
        .collect::<Result<_, _>>()?;
    let first = &read[0];
    for s in &read[1..] {
        if s.meta.shard_count != first.meta.shard_count {
            return Err(ShardError::Set(format!(
                "{} is one of {} shards, {} one of {}: not the same split",
                first.dir.display(),
                first.meta.shard_count,
                s.dir.display(),
                s.meta.shard_count
            )));
        }
        if s.meta.manifest != first.meta.manifest {
            return Err(ShardError::Set(format!(
                "{} and {} are shards of different datasets: {}",
                first.dir.display(),
                s.dir.display(),
                manifest_difference(&first.meta.manifest, &s.meta.manifest)
            )));
        }
        if s.meta.simulated_sensors != first.meta.simulated_sensors {
            return Err(ShardError::Set(format!(
                "{} simulated sensors [{}], {} [{}] (--sensors differs)",
                first.dir.display(),
                first.meta.simulated_sensors.join(", "),
                s.dir.display(),
                s.meta.simulated_sensors.join(", ")
            )));
        }
        if s.log.position_tolerance_m != first.log.position_tolerance_m {
            return Err(ShardError::Set(format!(
                "{} and {} state different capture-log tolerances",
                first.dir.display(),
                s.dir.display()
            )));
        }
    }
    let count = first.meta.shard_count;
    let mut by_index: BTreeMap<usize, &ReadShard> = BTreeMap::new();
    for s in &read {
        if let Some(other) = by_index.insert(s.meta.shard_index, s) {
            return Err(ShardError::Set(format!(
                "shard {} given twice: {} and {}",
                s.meta.shard(),
                other.dir.display(),
                s.dir.display()
            )));
        }
    }
    // Every given shard has a distinct index below `count`: the missing ones are `count − given`, and only the
    // first few are listed (a shard.json may claim a split into 10¹⁸ shards).
    let missing_total = count - by_index.len();
    if missing_total > 0 {
        let missing = (0..count)
            .filter(|i| !by_index.contains_key(i))
            .map(|i| format!("{i}/{count}"));
        return Err(ShardError::Set(format!(
            "shard{} {} missing (given: {})",
            if missing_total > 1 { "s" } else { "" },
            listed(missing, missing_total),
            by_index
                .values()
                .map(|s| format!("{} = {}", s.meta.shard(), s.dir.display()))
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    // Every frame exactly once, and every frame directory holding the same files.
    let mut owner: BTreeMap<usize, &ReadShard> = BTreeMap::new();
    let mut file_set: Option<(BTreeSet<String>, PathBuf)> = None;
    for s in by_index.values() {
        for (id, fdir) in &s.frame_dirs {
            if let Some(other) = owner.insert(*id, s) {
                return Err(ShardError::Set(format!(
                    "frame {} is in both {} and {}",
                    frame_dir_name(*id),
                    other.dir.display(),
                    s.dir.display()
                )));
            }
            let names = file_names(fdir)?;
            match &file_set {
                None => file_set = Some((names, fdir.clone())),
                Some((expected, where_)) if *expected != names => {
                    return Err(ShardError::Set(format!(
                        "{} holds [{}] but {} holds [{}]",
                        fdir.display(),
                        names.iter().cloned().collect::<Vec<_>>().join(", "),
                        where_.display(),
                        expected.iter().cloned().collect::<Vec<_>>().join(", ")
                    )));
                }
                Some(_) => {}
            }
        }
    }
    let frame_count = first.meta.manifest.frame_count;
    if owner.len() != frame_count || owner.keys().copied().ne(0..frame_count) {
        return Err(ShardError::Set(format!(
            "the shards hold {} of the dataset's {frame_count} frames",
            owner.len()
        )));
    }
    // The static scene, stored once: every shard wrote the same bytes, or none wrote one.
    let static_of = |s: &ReadShard| s.dir.join(STATIC_SCENE_FILE);
    let first_static = static_of(first);
    for s in &read[1..] {
        let other = static_of(s);
        let same = match (first_static.is_file(), other.is_file()) {
            (false, false) => true,
            (true, true) => same_bytes(&first_static, &other)?,
            _ => false,
        };
        if !same {
            return Err(ShardError::Set(format!(
                "{} and {} differ (or only one exists): shards of one dataset write the same static scene",
                first_static.display(),
                other.display()
            )));
        }
    }

    // All checked: write into a hidden sibling and rename it into place (crate::outputs).
    let staged = outputs::StagedDir::begin(out, false, &[]).map_err(|e| out_err(e.to_string()))?;
    write_merged(staged.path(), &by_index, first)?;
    staged.commit().map_err(|e| out_err(e.to_string()))?;
    Ok(MergeSummary {
        out: out.to_path_buf(),
        shards: count,
        frames: frame_count,
    })
}

/// Whether two files hold the same bytes, read in chunks (a static scene can be tens of MB).
fn same_bytes(a: &Path, b: &Path) -> Result<bool, ShardError> {
    use std::io::Read;
    let open = |p: &Path| {
        std::fs::File::open(p)
            .map(std::io::BufReader::new)
            .map_err(|e| shard_err(p, e.to_string()))
    };
    let (mut fa, mut fb) = (open(a)?, open(b)?);
    let (mut ba, mut bb) = (vec![0u8; 1 << 16], vec![0u8; 1 << 16]);
    loop {
        let na = read_full(&mut fa, &mut ba).map_err(|e| shard_err(a, e.to_string()))?;
        let nb = read_full(&mut fb, &mut bb).map_err(|e| shard_err(b, e.to_string()))?;
        if na != nb || ba[..na] != bb[..nb] {
            return Ok(false);
        }
        if na == 0 {
            return Ok(true);
        }
    }
    /// Fills `buf` as far as the file allows; the count read (less than `buf.len()` only at its end).
    fn read_full(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut n = 0;
        while n < buf.len() {
            match r.read(&mut buf[n..])? {
                0 => break,
                k => n += k,
            }
        }
        Ok(n)
    }
}

fn file_names(dir: &Path) -> Result<BTreeSet<String>, ShardError> {
    let rd = std::fs::read_dir(dir).map_err(|e| shard_err(dir, e.to_string()))?;
    let mut names = BTreeSet::new();
    for e in rd {
        let e = e.map_err(|e| shard_err(dir, e.to_string()))?;
        names.insert(e.file_name().to_string_lossy().into_owned());
    }
    Ok(names)
}

fn copy_dir(from: &Path, to: &Path) -> Result<(), ShardError> {
    let io = |p: &Path, e: std::io::Error| ShardError::Output {
        path: p.to_path_buf(),
        message: e.to_string(),
    };
    std::fs::create_dir_all(to).map_err(|e| io(to, e))?;
    for e in std::fs::read_dir(from).map_err(|e| io(from, e))? {
        let e = e.map_err(|e| io(from, e))?;
        let src = e.path();
        let dst = to.join(e.file_name());
        if e.file_type().map_err(|e| io(&src, e))?.is_dir() {
            copy_dir(&src, &dst)?;
        } else {
            std::fs::copy(&src, &dst).map_err(|e| io(&dst, e))?;
        }
    }
    Ok(())
}

fn write_merged(
    tmp: &Path,
    by_index: &BTreeMap<usize, &ReadShard>,
    first: &ReadShard,
) -> Result<(), ShardError> {
    let io = |p: &Path, e: std::io::Error| ShardError::Output {
        path: p.to_path_buf(),
        message: e.to_string(),
    };
    let frames_dir = tmp.join(FRAMES_DIR);
    std::fs::create_dir_all(&frames_dir).map_err(|e| io(&frames_dir, e))?;
    let mut log_frames = Vec::with_capacity(first.meta.manifest.frame_count);
    for s in by_index.values() {
        for (id, fdir) in &s.frame_dirs {
            copy_dir(fdir, &frames_dir.join(frame_dir_name(*id)))?;
        }
        log_frames.extend(s.log.frames.iter().cloned());
    }
    log_frames.sort_by_key(|f| f.frame);
    let static_scene = first.dir.join(STATIC_SCENE_FILE);
    if static_scene.is_file() {
        let to = tmp.join(STATIC_SCENE_FILE);
        std::fs::copy(&static_scene, &to).map_err(|e| io(&to, e))?;
    }
    let log = CaptureLog {
        position_tolerance_m: first.log.position_tolerance_m,
        frames: log_frames,
    };
    write_atomic(&tmp.join(CAPTURE_LOG_FILE), &to_json_bytes(&log))?;
    write_atomic(
        &tmp.join(MANIFEST_FILE),
        &to_json_bytes(&first.meta.manifest),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_specs_parse_and_reject_nonsense() {
        assert_eq!(
            "1/3".parse::<Shard>().unwrap(),
            Shard { index: 1, count: 3 }
        );
        assert_eq!("0/1".parse::<Shard>().unwrap().to_string(), "0/1");
        for bad in ["3/3", "1", "a/3", "1/0", "-1/3", "1/3/4"] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains(bad), "{bad}: {e}");
        }
    }

    /// Writes a shard directory `root/name` claiming shard `index/count` of a `frame_count`-frame dataset and
    /// listing `listed` frames, with a frame directory (and `labels.json`) for each of `on_disk` and a capture
    /// log of `logged`. No sensor files: the checks under test come first.
    fn fake_shard(
        root: &Path,
        name: &str,
        (index, count, frame_count): (usize, usize, usize),
        listed: &[usize],
        on_disk: &[usize],
        logged: &[usize],
    ) -> PathBuf {
        let dir = root.join(name);
        let scenario = crate::scenario::LoadedScenario::load("small")
            .unwrap()
            .scenario;
        let mut manifest =
            crate::generate::manifest_for(&scenario, &crate::generate::GenerateOptions::default());
        manifest.frame_count = frame_count;
        manifest.seed = None;
        for &f in on_disk {
            let fdir = dir.join(FRAMES_DIR).join(frame_dir_name(f));
            std::fs::create_dir_all(&fdir).unwrap();
            std::fs::write(
                fdir.join(LABELS_FILE),
                format!(r#"{{"frame": {f}, "seed": 0}}"#),
            )
            .unwrap();
        }
        std::fs::create_dir_all(&dir).unwrap();
        let log = CaptureLog {
            position_tolerance_m: 0.5,
            frames: logged
                .iter()
                .map(|&frame| super::super::CaptureFrame {
                    frame,
                    targets: vec![],
                    start_stamp_ns: None,
                    stop_stamp_ns: None,
                })
                .collect(),
        };
        write_atomic(&dir.join(CAPTURE_LOG_FILE), &to_json_bytes(&log)).unwrap();
        write_shard_manifest(
            &dir,
            &ShardManifest {
                format: SHARD_FORMAT_NAME.into(),
                format_version: SHARD_FORMAT_VERSION,
                shard_index: index,
                shard_count: count,
                frames: listed.to_vec(),
                simulated_sensors: vec![],
                manifest,
            },
        )
        .unwrap();
        dir
    }

    fn merge_err(shards: &[PathBuf], out: &Path) -> String {
        let started = std::time::Instant::now();
        let e = merge(shards, out).unwrap_err().to_string();
        assert!(
            started.elapsed().as_secs_f64() < 5.0,
            "took {:?}: {e}",
            started.elapsed()
        );
        assert!(!out.exists(), "{e}");
        e
    }

    fn assert_mentions(e: &str, needles: &[&str]) {
        for n in needles {
            assert!(e.contains(n), "expected {n:?} in: {e}");
        }
    }

    #[test]
    fn a_huge_shard_count_names_a_few_missing_shards_and_counts_the_rest() {
        // Was: every missing index listed in memory (10¹⁸ strings).
        let tmp = tempfile::tempdir().unwrap();
        let n = 1_000_000_000_000_000_000usize;
        let s0 = fake_shard(tmp.path(), "s0", (0, n, 3), &[0], &[0], &[0]);
        let e = merge_err(&[s0], &tmp.path().join("out"));
        assert_mentions(
            &e,
            &[
                "shards 1/1000000000000000000, 2/1000000000000000000",
                &format!(
                    "{MAX_LISTED}/1000000000000000000 and {} more missing",
                    n - 1 - MAX_LISTED
                ),
            ],
        );
        assert!(e.len() < 1000, "{e}");
    }

    #[test]
    fn a_huge_frame_count_is_checked_against_the_listed_frames_without_listing_it() {
        // Was: the shard's frames of `manifest.frame_count` listed before the comparison (10¹⁵ indices).
        let tmp = tempfile::tempdir().unwrap();
        let s0 = fake_shard(
            tmp.path(),
            "s0",
            (0, 1, 1_000_000_000_000_000),
            &[0, 1, 2],
            &[0, 1, 2],
            &[0, 1, 2],
        );
        let e = merge_err(&[s0], &tmp.path().join("out"));
        assert_mentions(
            &e,
            &[
                "s0/shard.json",
                "field `frames`",
                "lists 3 frames",
                "1000000000000000-frame dataset",
                "holds 1000000000000000",
            ],
        );
        assert!(e.len() < 1000, "{e}");
    }

    #[test]
    fn frames_that_are_not_the_shards_share_are_named() {
        let tmp = tempfile::tempdir().unwrap();
        let s1 = fake_shard(
            tmp.path(),
            "s1",
            (1, 3, 8),
            &[1, 5, 7],
            &[1, 4, 7],
            &[1, 4, 7],
        );
        let e = merge_err(&[s1], &tmp.path().join("out"));
        assert_mentions(
            &e,
            &["s1/shard.json", "`frames[1]`", "is 5", "shard 1/3 is 4"],
        );
    }

    #[test]
    fn many_missing_frame_directories_are_capped() {
        let tmp = tempfile::tempdir().unwrap();
        let all: Vec<usize> = (0..25).collect();
        let s0 = fake_shard(tmp.path(), "s0", (0, 1, 25), &all, &[0, 1, 2], &all);
        let e = merge_err(&[s0], &tmp.path().join("out"));
        assert_mentions(
            &e,
            &[
                "missing (22 of the 25",
                "000003, 000004",
                "000012 and 12 more",
            ],
        );
        assert!(!e.contains("000013"), "{e}");
    }

    #[test]
    fn a_capture_log_that_disagrees_names_the_first_difference() {
        let tmp = tempfile::tempdir().unwrap();
        let s0 = fake_shard(tmp.path(), "s0", (0, 1, 3), &[0, 1, 2], &[0, 1, 2], &[0, 2]);
        let e = merge_err(&[s0], &tmp.path().join("out"));
        assert_mentions(
            &e,
            &[
                "s0/capture_log.json",
                "logs 2 frames",
                "holds 3",
                "entry 1: logged 2, held 1",
            ],
        );
    }

    #[test]
    fn shards_partition_the_frames() {
        let n = 11;
        let mut all: Vec<usize> = (0..3)
            .flat_map(|i| Shard { index: i, count: 3 }.frames(n))
            .collect();
        all.sort();
        assert_eq!(all, (0..n).collect::<Vec<_>>());
        assert_eq!(Shard { index: 2, count: 3 }.frames(n), vec![2, 5, 8]);
        assert!(Shard { index: 4, count: 5 }.frames(3).is_empty());
        for n in 0..20 {
            for count in 1..7 {
                for index in 0..count {
                    let s = Shard { index, count };
                    assert_eq!(s.frame_len(n), s.frames(n).len(), "{s} of {n}");
                }
            }
        }
    }
}
