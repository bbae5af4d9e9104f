//! Where a command may write (docs/conventions.md, "Outputs"): never over, into or around what it reads, and
//! never over a directory that is not rigcal's own output.
//!
//! * [`check_file_output`] / [`check_dir_output`] compare an output with a command's [`Input`]s by their real
//!   paths ([`resolve`]: symlinks and `..` resolved, for paths that do not exist yet as far as they do), so
//!   `strip-truth DS DS/frames/..` is refused as surely as `strip-truth DS DS`.
//! * [`StagedDir`] is how a command writes a directory: into a hidden sibling, swapped in by a rename when
//!   complete. `--overwrite` replaces only a rigcal dataset, shard or stress run (never a directory of
//!   anything else, [`classify`]); the old one is removed only after the new one is in place, so a failed
//!   run leaves it as it was, and a failed run removes everything it created (the sibling, and any parent
//!   directories it had to create) and nothing else.
//! * [`CreatedDirs`] is the lighter guard of a command that writes into an output directory it may have to
//!   create (`verify`, `export`): on failure it removes the directories it created.

use std::path::{Component, Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use thiserror::Error;

use crate::dataset::{self, shard};

#[derive(Debug, Error)]
pub enum OutputError {
    #[error(
        "{output}: the output {relation} the {role} ({input}), which this command reads; choose an output \
         outside its inputs"
    )]
    Overlap {
        output: PathBuf,
        relation: &'static str,
        role: String,
        input: PathBuf,
    },
    #[error("{path}: {message}")]
    Refused { path: PathBuf, message: String },
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> OutputError + '_ {
    move |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// The real, absolute form of `path`: every component that exists is resolved as the kernel would (symlinks
/// followed, `..` taken from the real parent), the rest appended lexically.
pub fn resolve(path: &Path) -> Result<PathBuf, OutputError> {
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::env::current_dir().map_err(io_err(path))?.join(path)
    };
    let mut out = PathBuf::new();
    for c in abs.components() {
        match c {
            Component::Prefix(_) | Component::RootDir => out.push(c.as_os_str()),
            Component::CurDir => {}
            // `out` is real up to here (or lexical below a component that does not exist): its parent is the
            // real parent.
            Component::ParentDir => {
                out.pop();
            }
            Component::Normal(name) => {
                out.push(name);
                if let Ok(real) = std::fs::canonicalize(&out) {
                    out = real;
                }
            }
        }
    }
    Ok(out)
}

/// Something a command reads.
#[derive(Debug, Clone)]
pub struct Input {
    pub path: PathBuf,
    /// What it is to the command, for the message ("dataset's frames", "scenario file").
    pub role: &'static str,
    /// Whether everything below `path` is read too (a directory of scans): then no output may lie inside it.
    /// A dataset directory whose listed files are the inputs is not whole: `solve` writes its
    /// `calibration.json` beside them.
    pub whole: bool,
}

impl Input {
    /// A file, or a directory that may hold outputs beside what is read in it.
    pub fn at(path: impl Into<PathBuf>, role: &'static str) -> Self {
        Self {
            path: path.into(),
            role,
            whole: false,
        }
    }

    /// A directory read as a whole.
    pub fn tree(path: impl Into<PathBuf>, role: &'static str) -> Self {
        Self {
            path: path.into(),
            role,
            whole: true,
        }
    }
}

/// The inputs of a command that reads dataset `dir`: its manifest, capture log and frames, and the
/// directory itself (which no output may be, or contain).
pub fn dataset_inputs(dir: &Path) -> Vec<Input> {
    vec![
        Input::at(dir, "dataset"),
        Input::at(dir.join(dataset::MANIFEST_FILE), "dataset's manifest"),
        Input::at(dir.join(dataset::CAPTURE_LOG_FILE), "dataset's capture log"),
        Input::tree(dir.join(dataset::FRAMES_DIR), "dataset's frames"),
    ]
}

fn overlap(output: &Path, input: &Input, output_is_dir: bool) -> Result<(), OutputError> {
    let out = resolve(output)?;
    let inp = resolve(&input.path)?;
    let relation = if out == inp {
        Some("is")
    } else if input.whole && out.starts_with(&inp) {
        Some("lies inside")
    } else if output_is_dir && inp.starts_with(&out) {
        Some("contains")
    } else {
        None
    };
    match relation {
        Some(relation) => Err(OutputError::Overlap {
            output: output.to_path_buf(),
            relation,
            role: input.role.to_string(),
            input: input.path.clone(),
        }),
        None => Ok(()),
    }
}

/// Refuses an output file that is one of `inputs`, lies inside a whole input, or is a directory.
pub fn check_file_output(output: &Path, inputs: &[Input]) -> Result<(), OutputError> {
    for input in inputs {
        overlap(output, input, false)?;
    }
    if output.is_dir() {
        return Err(OutputError::Refused {
            path: output.to_path_buf(),
            message: "is a directory; the output is a file".into(),
        });
    }
    Ok(())
}

/// Refuses an output directory that is one of `inputs`, lies inside a whole input, or contains an input.
pub fn check_dir_output(output: &Path, inputs: &[Input]) -> Result<(), OutputError> {
    for input in inputs {
        overlap(output, input, true)?;
    }
    if output.exists() && !output.is_dir() {
        return Err(OutputError::Refused {
            path: output.to_path_buf(),
            message: "exists and is not a directory".into(),
        });
    }
    Ok(())
}

/// What a directory holds, as far as replacing it is concerned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Existing {
    Missing,
    Empty,
    /// A rigcal output: one of [`DATASET`], [`SHARD`], [`INCOMPLETE_DATASET`], [`STRESS_RUN`].
    Rigcal(&'static str),
    /// Anything else: never replaced.
    Foreign,
}

pub const DATASET: &str = "dataset";
pub const SHARD: &str = "dataset shard";
pub const INCOMPLETE_DATASET: &str = "incomplete dataset";
pub const STRESS_RUN: &str = "stress run";

/// Whether `dir` is missing, empty, one of rigcal's outputs, or something else.
pub fn classify(dir: &Path) -> Result<Existing, OutputError> {
    let meta = match std::fs::metadata(dir) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Existing::Missing),
        Err(e) => return Err(io_err(dir)(e)),
    };
    if !meta.is_dir() {
        return Ok(Existing::Foreign);
    }
    let names: Vec<String> = std::fs::read_dir(dir)
        .map_err(io_err(dir))?
        .map(|e| {
            e.map(|e| e.file_name().to_string_lossy().into_owned())
                .map_err(io_err(dir))
        })
        .collect::<Result<_, _>>()?;
    if names.is_empty() {
        return Ok(Existing::Empty);
    }
    let has = |n: &str| names.iter().any(|x| x == n);
    if has(dataset::MANIFEST_FILE) && is_rigcal_manifest(&dir.join(dataset::MANIFEST_FILE)) {
        return Ok(Existing::Rigcal(DATASET));
    }
    if has(shard::SHARD_FILE) {
        return Ok(Existing::Rigcal(SHARD));
    }
    if has(crate::stress::RUN_FILE) {
        return Ok(Existing::Rigcal(STRESS_RUN));
    }
    // What an interrupted generate of an earlier rigcal left: frames and at most the capture log.
    let leftovers = [dataset::FRAMES_DIR, dataset::CAPTURE_LOG_FILE];
    if has(dataset::FRAMES_DIR)
        && names
            .iter()
            .all(|n| leftovers.contains(&n.as_str()) || n.starts_with('.'))
    {
        return Ok(Existing::Rigcal(INCOMPLETE_DATASET));
    }
    Ok(Existing::Foreign)
}

fn is_rigcal_manifest(path: &Path) -> bool {
    #[derive(serde::Deserialize)]
    struct Head {
        format: String,
    }
    std::fs::read(path)
        .ok()
        .and_then(|b| serde_json::from_slice::<Head>(&b).ok())
        .is_some_and(|h| h.format == dataset::FORMAT_NAME)
}

/// Directories a command created (outermost first), removed again if it fails.
#[derive(Debug)]
pub struct CreatedDirs {
    created: Vec<PathBuf>,
    /// Whether the innermost directory is the command's output (removed with what the run wrote into it)
    /// rather than a parent of one (removed only while empty).
    output: bool,
    kept: bool,
}

impl CreatedDirs {
    /// Creates the output directory `dir` and its missing parents, remembering which it created.
    pub fn create(dir: &Path) -> Result<Self, OutputError> {
        Self::create_as(dir, true)
    }

    /// Creates `dir`, the parent of an output, and its missing parents.
    fn create_parents(dir: &Path) -> Result<Self, OutputError> {
        Self::create_as(dir, false)
    }

    fn create_as(dir: &Path, output: bool) -> Result<Self, OutputError> {
        let mut missing = Vec::new();
        let mut p = dir;
        while !p.as_os_str().is_empty() && !p.exists() {
            missing.push(p.to_path_buf());
            match p.parent() {
                Some(parent) => p = parent,
                None => break,
            }
        }
        missing.reverse();
        let mut made = Self {
            created: Vec::new(),
            output,
            kept: false,
        };
        for d in missing {
            match std::fs::create_dir(&d) {
                Ok(()) => made.created.push(d),
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
                Err(e) => return Err(io_err(&d)(e)),
            }
        }
        Ok(made)
    }

    /// The command succeeded: keep what it created.
    pub fn keep(mut self) {
        self.kept = true;
    }

    /// Whether `dir` (the one passed to [`create`](Self::create)) was created by this run.
    pub fn created_any(&self) -> bool {
        !self.created.is_empty()
    }
}

impl Drop for CreatedDirs {
    fn drop(&mut self) {
        if self.kept {
            return;
        }
        // An output directory created by this run holds only what it wrote; parents were empty when created
        // and are removed only while they still are (another run may have begun writing beside).
        let mut dirs = self.created.iter().rev();
        if self.output {
            if let Some(inner) = dirs.next() {
                let _ = std::fs::remove_dir_all(inner);
            }
        }
        for d in dirs {
            let _ = std::fs::remove_dir(d);
        }
    }
}

static STAGE_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A directory written under a hidden sibling name and swapped into place by [`commit`](Self::commit).
/// Dropped without a commit, it removes the sibling and the parents it created; the target is untouched.
#[derive(Debug)]
pub struct StagedDir {
    target: PathBuf,
    staging: PathBuf,
    existing: Existing,
    parents: Option<CreatedDirs>,
    committed: bool,
}

impl StagedDir {
    /// Prepares to write `target`. It may be missing or empty; with `overwrite`, a rigcal output of one of
    /// the kinds in `replaceable`. Anything else is refused before anything is written.
    pub fn begin(
        target: &Path,
        overwrite: bool,
        replaceable: &[&'static str],
    ) -> Result<Self, OutputError> {
        let refuse = |message: String| OutputError::Refused {
            path: target.to_path_buf(),
            message,
        };
        let existing = classify(target)?;
        match existing {
            Existing::Missing | Existing::Empty => {}
            Existing::Rigcal(kind) if replaceable.contains(&kind) => {
                if !overwrite {
                    return Err(refuse(format!(
                        "already holds a {kind}; pass --overwrite to replace it"
                    )));
                }
            }
            Existing::Rigcal(kind) => {
                return Err(refuse(format!(
                    "holds a {kind}, which this command does not replace; choose a new or empty directory"
                )))
            }
            Existing::Foreign if !target.is_dir() => {
                return Err(refuse("exists and is not a directory".into()))
            }
            Existing::Foreign if replaceable.is_empty() => {
                return Err(refuse(
                    "is not empty; choose a new or empty directory".into(),
                ))
            }
            Existing::Foreign => {
                return Err(refuse(format!(
                    "is not empty and holds no rigcal output (rigcal replaces only a {}); choose a new or \
                     empty directory",
                    replaceable.join(" or ")
                )))
            }
        }
        let parent = match target.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let name = target
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .ok_or_else(|| refuse("names no directory (it ends in `..` or is a root)".into()))?;
        let parents = CreatedDirs::create_parents(&parent)?;
        // A run killed outright leaves its sibling behind (safe to delete); a retry, possibly with the same
        // process id (a restarted container), takes the next free name.
        let staging = loop {
            let n = STAGE_COUNTER.fetch_add(1, Ordering::Relaxed);
            let candidate = parent.join(format!(".{name}.rigcal-new-{}-{n}", std::process::id()));
            match std::fs::create_dir(&candidate) {
                Ok(()) => break candidate,
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists && n < 10_000 => continue,
                Err(e) => return Err(io_err(&candidate)(e)),
            }
        };
        Ok(Self {
            target: target.to_path_buf(),
            staging,
            existing,
            parents: Some(parents),
            committed: false,
        })
    }

    /// Where to write.
    pub fn path(&self) -> &Path {
        &self.staging
    }

    /// Swaps the written directory into place; an old rigcal output there is removed only once the new one
    /// is in place.
    pub fn commit(mut self) -> Result<PathBuf, OutputError> {
        let target = self.target.clone();
        if let Existing::Rigcal(_) = self.existing {
            let parent = self.staging.parent().unwrap_or(Path::new("."));
            let name = target
                .file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default();
            let n = STAGE_COUNTER.fetch_add(1, Ordering::Relaxed);
            let old = parent.join(format!(".{name}.rigcal-old-{}-{n}", std::process::id()));
            std::fs::rename(&target, &old).map_err(io_err(&target))?;
            if let Err(e) = std::fs::rename(&self.staging, &target) {
                // Put the old one back: the command failed, and the target is as it was.
                let _ = std::fs::rename(&old, &target);
                return Err(io_err(&target)(e));
            }
            self.committed = true;
            std::fs::remove_dir_all(&old).map_err(io_err(&old))?;
        } else {
            // Onto a missing or empty directory, a rename is atomic (it fails if files appeared meanwhile).
            std::fs::rename(&self.staging, &target).map_err(io_err(&target))?;
            self.committed = true;
        }
        if let Some(p) = self.parents.take() {
            p.keep();
        }
        Ok(target)
    }
}

impl Drop for StagedDir {
    fn drop(&mut self) {
        if !self.committed {
            let _ = std::fs::remove_dir_all(&self.staging);
        }
        // `parents` drops here: kept after a commit, removed (while empty) otherwise.
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(p: &Path, s: &str) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, s).unwrap();
    }

    fn fake_dataset(dir: &Path) {
        write(
            &dir.join(dataset::MANIFEST_FILE),
            &format!(r#"{{"format": "{}"}}"#, dataset::FORMAT_NAME),
        );
        write(&dir.join("frames/000000/lidar.pcd"), "scan");
    }

    fn listing(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn resolve_sees_through_dot_dot_and_symlinks() {
        let t = tempfile::tempdir().unwrap();
        let ds = t.path().join("ds");
        std::fs::create_dir_all(ds.join("frames")).unwrap();
        let real = resolve(&ds).unwrap();
        assert_eq!(resolve(&ds.join("frames/..")).unwrap(), real);
        assert_eq!(resolve(&ds.join("frames/../.")).unwrap(), real);
        std::os::unix::fs::symlink(&ds, t.path().join("link")).unwrap();
        assert_eq!(resolve(&t.path().join("link")).unwrap(), real);
        // A path that does not exist yet resolves as far as it does.
        assert_eq!(
            resolve(&t.path().join("link/new/../x")).unwrap(),
            real.join("x")
        );
    }

    #[test]
    fn an_output_over_into_or_around_an_input_is_refused() {
        let t = tempfile::tempdir().unwrap();
        let ds = t.path().join("ds");
        fake_dataset(&ds);
        let inputs = dataset_inputs(&ds);
        for (out, relation) in [
            (ds.join("frames/.."), "is"),
            (ds.clone(), "is"),
            (ds.join("manifest.json"), "is"),
            (ds.join("frames/000000/x"), "lies inside"),
        ] {
            let e = check_file_output(&out, &inputs).unwrap_err().to_string();
            assert!(e.contains(relation), "{out:?}: {e}");
        }
        check_file_output(&ds.join("calibration.json"), &inputs).unwrap();
        let e = check_dir_output(t.path(), &inputs).unwrap_err().to_string();
        assert!(e.contains("contains the dataset"), "{e}");
        check_dir_output(&ds.join("verify"), &inputs).unwrap();
        let e = check_dir_output(&ds.join("frames/v"), &inputs)
            .unwrap_err()
            .to_string();
        assert!(e.contains("lies inside the dataset's frames"), "{e}");
    }

    #[test]
    fn classify_tells_rigcal_outputs_from_anything_else() {
        let t = tempfile::tempdir().unwrap();
        assert_eq!(classify(&t.path().join("no")).unwrap(), Existing::Missing);
        assert_eq!(classify(t.path()).unwrap(), Existing::Empty);
        let ds = t.path().join("ds");
        fake_dataset(&ds);
        assert_eq!(classify(&ds).unwrap(), Existing::Rigcal(DATASET));
        let other = t.path().join("home");
        write(&other.join("thesis.tex"), "years of work");
        assert_eq!(classify(&other).unwrap(), Existing::Foreign);
        // A manifest.json of something else is not a dataset.
        let js = t.path().join("js");
        write(&js.join("manifest.json"), r#"{"format": "webapp"}"#);
        write(&js.join("frames/a"), "");
        assert_eq!(classify(&js).unwrap(), Existing::Foreign);
    }

    #[test]
    fn a_staged_directory_replaces_only_on_commit_and_only_rigcal_outputs() {
        let t = tempfile::tempdir().unwrap();
        let ds = t.path().join("ds");
        fake_dataset(&ds);
        let e = StagedDir::begin(&ds, false, &[DATASET])
            .unwrap_err()
            .to_string();
        assert!(e.contains("--overwrite"), "{e}");
        // A failed run (dropped before its commit) leaves the old dataset and no sibling.
        let staged = StagedDir::begin(&ds, true, &[DATASET]).unwrap();
        write(&staged.path().join("manifest.json"), "new");
        drop(staged);
        assert_eq!(listing(t.path()), vec!["ds"]);
        assert_eq!(listing(&ds), vec!["frames", "manifest.json"]);
        // A committed one swaps in whole, old files gone.
        let staged = StagedDir::begin(&ds, true, &[DATASET]).unwrap();
        write(&staged.path().join("new.txt"), "new");
        staged.commit().unwrap();
        assert_eq!(listing(&ds), vec!["new.txt"]);
        assert_eq!(listing(t.path()), vec!["ds"]);
        // Never a directory of anything else, overwrite or not.
        let home = t.path().join("home");
        write(&home.join("thesis.tex"), "years of work");
        let e = StagedDir::begin(&home, true, &[DATASET])
            .unwrap_err()
            .to_string();
        assert!(e.contains("holds no rigcal output"), "{e}");
        assert_eq!(listing(&home), vec!["thesis.tex"]);
    }

    #[test]
    fn a_failed_run_removes_the_parents_it_created_and_nothing_else() {
        let t = tempfile::tempdir().unwrap();
        let target = t.path().join("a/b/ds");
        let staged = StagedDir::begin(&target, false, &[DATASET]).unwrap();
        assert!(t.path().join("a/b").is_dir());
        drop(staged);
        assert!(listing(t.path()).is_empty(), "{:?}", listing(t.path()));
        // Onto an empty directory that exists: it stays after a failure, is replaced on commit.
        let empty = t.path().join("empty");
        std::fs::create_dir(&empty).unwrap();
        drop(StagedDir::begin(&empty, false, &[DATASET]).unwrap());
        assert!(empty.is_dir());
        let staged = StagedDir::begin(&empty, false, &[DATASET]).unwrap();
        write(&staged.path().join("x"), "");
        staged.commit().unwrap();
        assert_eq!(listing(&empty), vec!["x"]);
    }

    #[test]
    fn created_dirs_are_removed_on_failure_and_kept_on_success() {
        let t = tempfile::tempdir().unwrap();
        let out = t.path().join("x/verify");
        let made = CreatedDirs::create(&out).unwrap();
        assert!(made.created_any());
        write(&out.join("report.json"), "{}");
        drop(made);
        assert!(listing(t.path()).is_empty());
        CreatedDirs::create(&out).unwrap().keep();
        assert!(out.is_dir());
        // An existing directory is not the run's to remove.
        let again = CreatedDirs::create(&out).unwrap();
        assert!(!again.created_any());
        drop(again);
        assert!(out.is_dir());
    }
}
