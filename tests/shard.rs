//! The scale-out check: `generate --shard I/3` for I = 0, 1, 2 then `dataset merge` equals an unsharded
//! `generate`, every file byte for byte (manifest and capture log included); and sets of shards that do not
//! belong together are refused with a clear error, leaving nothing at the output.

mod files;
use files::files_under;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const LIDARS: &str = "lidar_left,lidar_right";

fn rigcal() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rigcal"))
}

fn ok(o: Output, what: &str) -> Output {
    assert!(
        o.status.success(),
        "{what} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    o
}

/// `rigcal generate --quiet --out OUT ARGS…`.
fn generate(out: &Path, args: &[&str]) {
    ok(
        rigcal()
            .args(["generate", "--quiet", "--out"])
            .arg(out)
            .args(args)
            .output()
            .unwrap(),
        "generate",
    );
}

fn merge(shards: &[&Path], out: &Path) -> Output {
    rigcal()
        .args(["dataset", "merge"])
        .args(shards)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

/// The `small` preset with one camera sample per pixel (the camera files must merge byte for byte too, and
/// one sample keeps the test cheap).
fn cheap_scenario(dir: &Path) -> PathBuf {
    let o = ok(
        rigcal().args(["scenario", "small"]).output().unwrap(),
        "scenario",
    );
    let src = String::from_utf8(o.stdout).unwrap();
    assert!(src.contains("samples_per_pixel = 16"));
    let path = dir.join("small-1spp.toml");
    std::fs::write(
        &path,
        src.replace("samples_per_pixel = 16", "samples_per_pixel = 1"),
    )
    .unwrap();
    path
}

#[test]
fn three_shards_merged_equal_the_unsharded_dataset_byte_for_byte() {
    let tmp = tempfile::tempdir().unwrap();
    let scenario = cheap_scenario(tmp.path());
    let scenario = scenario.to_str().unwrap();
    let args = ["--scenario", scenario, "--seed", "11"];
    let full = tmp.path().join("full");
    generate(&full, &args);
    let shards: Vec<PathBuf> = (0..3).map(|i| tmp.path().join(format!("s{i}"))).collect();
    for (i, dir) in shards.iter().enumerate() {
        let spec = format!("{i}/3");
        generate(dir, &[&args[..], &["--shard", &spec]].concat());
        // A shard is not a dataset: the solver refuses it and names the fix.
        assert!(!dir.join("manifest.json").exists() && dir.join("shard.json").exists());
    }
    // Shard 1 of the 8 frames holds frames 1, 4 and 7, under their global ids.
    let s1: Vec<PathBuf> = files_under(&shards[1].join("frames"))
        .into_iter()
        .filter(|p| p.ends_with("labels.json"))
        .collect();
    assert_eq!(
        s1,
        [
            PathBuf::from("000001/labels.json"),
            "000004/labels.json".into(),
            "000007/labels.json".into()
        ]
    );
    let o = rigcal().arg("solve").arg(&shards[0]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("dataset merge"));

    // Any order on the command line.
    let merged = tmp.path().join("merged");
    ok(
        merge(&[&shards[2], &shards[0], &shards[1]], &merged),
        "merge",
    );
    let (fa, fb) = (files_under(&full), files_under(&merged));
    assert_eq!(fa, fb);
    for name in [
        "manifest.json",
        "capture_log.json",
        "frames/000005/camera.png",
    ] {
        assert!(fa.contains(&PathBuf::from(name)), "{name} not generated");
    }
    for f in &fa {
        assert!(
            std::fs::read(full.join(f)).unwrap() == std::fs::read(merged.join(f)).unwrap(),
            "{} differs between the unsharded and the merged dataset",
            f.display()
        );
    }
    // No temporary left beside the output.
    let names: Vec<String> = std::fs::read_dir(tmp.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
}

/// Asserts that merging `shards` into a fresh directory fails with exit 2 and a message containing every
/// one of `needles`, and leaves nothing behind (no output, no temporary).
fn assert_refused(tmp: &Path, shards: &[&Path], needles: &[&str]) {
    let out = tmp.join("out");
    let o = merge(shards, &out);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "expected {n:?} in: {err}");
    }
    assert!(!out.exists(), "partial output left behind: {err}");
    let leftovers: Vec<String> = std::fs::read_dir(tmp)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn shard_sets_that_do_not_belong_together_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let t = tmp.path();
    let shard = |name: &str, spec: &str, seed: &str, sensors: &str| {
        let dir = t.join(name);
        generate(
            &dir,
            &[
                "--scenario",
                "small",
                "--seed",
                seed,
                "--sensors",
                sensors,
                "--shard",
                spec,
            ],
        );
        dir
    };
    let s0 = shard("s0", "0/3", "1", LIDARS);
    let s1 = shard("s1", "1/3", "1", LIDARS);
    let s2 = shard("s2", "2/3", "1", LIDARS);
    let s2_seed2 = shard("s2-seed2", "2/3", "2", LIDARS);
    let s2_left = shard("s2-left", "2/3", "1", "lidar_left");
    let h1 = shard("h1", "1/2", "1", LIDARS);

    assert_refused(t, &[&s0, &s1], &["shard 2/3 missing", "s0", "s1"]);
    assert_refused(
        t,
        &[&s0, &s1, &s2_seed2],
        &["different datasets", "seed 1 vs 2"],
    );
    assert_refused(t, &[&s0, &s1, &s1], &["shard 1/3 given twice"]);
    assert_refused(t, &[&s0, &s1, &s2, &h1], &["not the same split"]);
    assert_refused(t, &[&s0, &s1, &s2_left], &["--sensors differs"]);

    // Shards that wrote different static scenes, or where one wrote none, are not one dataset.
    let static_scene = s1.join(rigcal::dataset::STATIC_SCENE_FILE);
    let original = std::fs::read(&static_scene).unwrap();
    let mut changed = original.clone();
    *changed.last_mut().unwrap() ^= 1;
    std::fs::write(&static_scene, &changed).unwrap();
    assert_refused(t, &[&s0, &s1, &s2], &["s1/scene_static.glb", "differ"]);
    std::fs::remove_file(&static_scene).unwrap();
    assert_refused(
        t,
        &[&s0, &s1, &s2],
        &["s1/scene_static.glb", "only one exists"],
    );
    std::fs::write(&static_scene, &original).unwrap();

    // An interrupted shard (no shard.json yet) and a shard that lost a frame.
    let cut = t.join("s2-cut");
    std::fs::rename(&s2, &cut).unwrap();
    std::fs::copy(cut.join("shard.json"), t.join("keep.json")).unwrap();
    std::fs::remove_file(cut.join("shard.json")).unwrap();
    assert_refused(t, &[&s0, &s1, &cut], &["s2-cut", "interrupted"]);
    std::fs::rename(t.join("keep.json"), cut.join("shard.json")).unwrap();
    std::fs::remove_dir_all(cut.join("frames/000005")).unwrap();
    assert_refused(t, &[&s0, &s1, &cut], &["s2-cut", "missing", "000005"]);

    // A non-empty output is never touched.
    let full = t.join("s0-again");
    generate(
        &full,
        &[
            "--scenario",
            "small",
            "--seed",
            "1",
            "--sensors",
            LIDARS,
            "--shard",
            "0/1",
        ],
    );
    let o = merge(&[&s0, &s1, &shard("s2b", "2/3", "1", LIDARS)], &full);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not an empty directory"));
    assert!(full.join("shard.json").exists() && !full.join("manifest.json").exists());

    // A one-shard "split" merges into a dataset with every frame.
    let one = t.join("one");
    ok(merge(&[&full], &one), "merge of 0/1");
    assert_eq!(rigcal::dataset::list_frames(&one).unwrap().len(), 8);
    assert!(rigcal::dataset::RecordedDataset::open(&one).is_ok());
}
