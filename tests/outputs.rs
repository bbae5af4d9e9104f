//! Nothing given is destroyed (docs/conventions.md "Outputs"): no command writes over, into or
//! around one of its inputs, `--overwrite` replaces only rigcal's own output (and only once the new one is
//! complete), and a failing command leaves nothing behind. Every case runs the binary and checks that the
//! input tree hashes the same before and after.

use std::path::{Path, PathBuf};
use std::process::Output;

mod common;
use common::{rigcal, tree};

fn text(o: &Output) -> String {
    format!(
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let p = e.unwrap().path();
        let dst = to.join(p.file_name().unwrap());
        if p.is_dir() {
            copy_dir(&p, &dst);
        } else {
            std::fs::copy(&p, &dst).unwrap();
        }
    }
}

/// A copy of the committed real-rig example (three frames, no ground truth) in a scratch directory.
fn example_dataset(tmp: &Path) -> PathBuf {
    let ds = tmp.join("ds");
    copy_dir(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("datasets/real-paper"),
        &ds,
    );
    ds
}

/// Runs `args`, expects exit 2 with every fragment in its output, and `watched` unchanged.
fn refused(args: &[&str], fragments: &[&str], watched: &Path) {
    let before = tree(watched);
    let o = rigcal(args);
    assert_eq!(o.status.code(), Some(2), "{args:?}\n{}", text(&o));
    for f in fragments {
        assert!(text(&o).contains(f), "{args:?}: no {f:?} in\n{}", text(&o));
    }
    assert_eq!(
        tree(watched),
        before,
        "{args:?} changed {}",
        watched.display()
    );
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn strip_truth_never_writes_over_or_around_its_source() {
    let t = tempfile::tempdir().unwrap();
    let ds = example_dataset(t.path());
    let d = s(&ds);
    let frames_up = ds.join("frames/..");
    let link = t.path().join("link");
    std::os::unix::fs::symlink(&ds, &link).unwrap();
    for dst in [
        frames_up.as_path(),
        ds.as_path(),
        link.as_path(),
        &ds.join("stripped"),
    ] {
        let mut args = vec!["dataset", "strip-truth", "--overwrite", d, s(dst)];
        refused(&args, &["source dataset", "choose an output outside"], &ds);
        args.remove(2);
        refused(&args, &["source dataset"], &ds);
    }
    // The parent of the source contains it.
    refused(
        &["dataset", "strip-truth", "--overwrite", d, s(t.path())],
        &["contains the source dataset"],
        t.path(),
    );
}

#[test]
fn overwrite_replaces_only_rigcal_output_and_only_when_complete() {
    let t = tempfile::tempdir().unwrap();
    let ds = example_dataset(t.path());
    // Not a dataset: left alone, overwrite or not.
    let home = t.path().join("home");
    std::fs::create_dir(&home).unwrap();
    std::fs::write(home.join("thesis.tex"), "years of work").unwrap();
    refused(
        &["dataset", "strip-truth", "--overwrite", s(&ds), s(&home)],
        &["holds no rigcal output", "choose a new or empty directory"],
        &home,
    );
    refused(
        &[
            "generate",
            "--scenario",
            "small",
            "--quiet",
            "--overwrite",
            "--out",
            s(&home),
        ],
        &["holds no rigcal output"],
        &home,
    );
    // A dataset: replaced whole with --overwrite, refused without.
    let copy = t.path().join("copy");
    let o = rigcal(&["dataset", "strip-truth", s(&ds), s(&copy)]);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::write(copy.join("stale.txt"), "from before").unwrap();
    refused(
        &["dataset", "strip-truth", s(&ds), s(&copy)],
        &["already holds a dataset", "--overwrite"],
        &copy,
    );
    let o = rigcal(&["dataset", "strip-truth", "--overwrite", s(&ds), s(&copy)]);
    assert!(o.status.success(), "{}", text(&o));
    assert!(!copy.join("stale.txt").exists(), "the old dataset was kept");
    assert!(copy.join("manifest.json").exists());
    // Nothing but the two datasets, the home and the link-free scratch is left: no staging sibling.
    let mut names: Vec<String> = std::fs::read_dir(t.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["copy", "ds", "home"]);
}

#[test]
fn generate_refuses_an_output_holding_its_scenario() {
    let t = tempfile::tempdir().unwrap();
    let dir = t.path().join("work");
    std::fs::create_dir(&dir).unwrap();
    let o = rigcal(&["scenario", "small"]);
    assert!(o.status.success(), "{}", text(&o));
    let scenario = dir.join("mine.toml");
    std::fs::write(&scenario, &o.stdout).unwrap();
    refused(
        &[
            "generate",
            "--scenario",
            s(&scenario),
            "--quiet",
            "--overwrite",
            "--out",
            s(&dir),
        ],
        &["contains the scenario file"],
        &dir,
    );
    refused(
        &[
            "generate",
            "--scenario",
            s(&scenario),
            "--quiet",
            "--out",
            s(&scenario),
        ],
        &["is the scenario file"],
        &dir,
    );
}

#[test]
fn solve_verify_and_export_never_write_over_their_inputs() {
    let t = tempfile::tempdir().unwrap();
    let ds = example_dataset(t.path());
    let d = s(&ds);
    for out in [
        "manifest.json",
        "capture_log.json",
        "frames/000000/lidar_left.pcd",
        ".",
    ] {
        let out = ds.join(out);
        refused(&["solve", d, "--out", s(&out)], &["dataset"], &ds);
    }
    // A calibration to verify and export.
    let o = rigcal(&["solve", d]);
    assert!(o.status.success(), "{}", text(&o));
    let cal = ds.join("calibration.json");
    for out in [
        ds.clone(),
        ds.join("frames"),
        t.path().to_path_buf(),
        cal.clone(),
    ] {
        refused(
            &["verify", d, "--out", s(&out)],
            &["choose an output outside"],
            &ds,
        );
        refused(
            &["export", d, "--out", s(&out)],
            &["choose an output outside"],
            &ds,
        );
    }
}

#[test]
fn a_failing_command_leaves_nothing_behind() {
    let t = tempfile::tempdir().unwrap();
    let ds = example_dataset(t.path());
    let d = s(&ds);
    let out = t.path().join("new/verify");
    // No calibration.json yet: verify fails after choosing its output, and removes what it created.
    refused(&["verify", d, "--out", s(&out)], &["calibration.json"], &ds);
    assert!(
        !t.path().join("new").exists(),
        "verify left its output directory"
    );
    refused(&["export", d, "--out", s(&out)], &["calibration.json"], &ds);
    assert!(
        !t.path().join("new").exists(),
        "export left its output directory"
    );
    // A generate that fails before writing (a sensor the scenario lacks) creates nothing.
    let gen_out = t.path().join("a/b/gen");
    let o = rigcal(&[
        "generate",
        "--scenario",
        "small",
        "--quiet",
        "--sensors",
        "nope",
        "--out",
        s(&gen_out),
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o));
    assert!(!t.path().join("a").exists(), "generate left directories");
}

#[test]
fn verify_and_solve_on_a_shard_say_merge_first() {
    let t = tempfile::tempdir().unwrap();
    let shard = t.path().join("s0");
    let o = rigcal(&[
        "generate",
        "--scenario",
        "small",
        "--ideal",
        "--quiet",
        "--sensors",
        "lidar_left",
        "--shard",
        "0/4",
        "--out",
        s(&shard),
    ]);
    assert!(o.status.success(), "{}", text(&o));
    std::fs::write(shard.join("calibration.json"), r#"{"sensors": []}"#).unwrap();
    refused(&["verify", s(&shard)], &["merge the shards first"], &shard);
    refused(&["solve", s(&shard)], &["rigcal dataset merge"], &shard);
    // Merging into a directory inside a shard writes into an input.
    refused(
        &["dataset", "merge", s(&shard), "--out", s(&shard.join("m"))],
        &["lies inside the shard"],
        &shard,
    );
}
