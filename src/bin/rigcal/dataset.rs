//! `rigcal dataset merge | strip-truth | import-bag | export-bag`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use rigcal::dataset::bag;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Join the shards of `generate --shard I/N` (all N of them) into the dataset an unsharded run writes.
    Merge {
        /// The shard directories, in any order.
        #[arg(required = true)]
        shards: Vec<PathBuf>,
        /// Output directory (must not exist, or be empty).
        #[arg(long)]
        out: PathBuf,
    },
    /// Copy a generated dataset as a real rig would have recorded it: no ground truth, scenario, labels,
    /// EXR or glTF; scans without the simulator's `target` field (docs/real-rig.md).
    StripTruth {
        /// The generated dataset.
        src: PathBuf,
        /// Where the copy goes (must not exist, unless --overwrite).
        dst: PathBuf,
        #[arg(long)]
        overwrite: bool,
    },
    /// Read a ROS 2 recording (rosbag2 in MCAP: a .mcap file or a rosbag2 directory) as a dataset without
    /// ground truth, cut into standing frames by the capture log's spans (docs/dataset.md, "ROS 2 bags").
    ImportBag(ImportBagArgs),
    /// Write a dataset as a ROS 2 bag (rosbag2 MCAP) for ros2 bag play, Foxglove and RViz, and its capture
    /// log with the spans of the synthesised timeline beside it (BAG.capture_log.json).
    ExportBag {
        /// The dataset.
        dir: PathBuf,
        /// The bag file to write (.mcap).
        #[arg(long)]
        out: PathBuf,
        /// A calibration (calibration.json) to add to /tf_static as a second tree (`*_calibrated` frames).
        #[arg(long)]
        calibration: Option<PathBuf>,
    },
}

#[derive(clap::Args)]
pub struct ImportBagArgs {
    /// The bag: a .mcap file, or a rosbag2 directory holding metadata.yaml and its .mcap files.
    bag: PathBuf,
    /// The operator's capture log, each frame with its span (`start_stamp_ns`, `stop_stamp_ns`).
    #[arg(long)]
    capture_log: PathBuf,
    /// The nominal rig with every σ, the datasheets and the targets: a rig description, or a dataset
    /// manifest (its `nominal` is taken).
    #[arg(long)]
    nominal: PathBuf,
    /// Output dataset directory (must not exist, or be empty, unless --overwrite).
    #[arg(long)]
    out: PathBuf,
    /// The topic of a sensor, `SENSOR=TOPIC` (repeatable); a sensor not named is found by message type.
    #[arg(long = "topic", value_name = "SENSOR=TOPIC")]
    topics: Vec<String>,
    /// Take the sensor poses from the bag's /tf_static and the camera intrinsics from its CameraInfo
    /// (the σ, datasheets and targets still from --nominal).
    #[arg(long)]
    nominal_from_bag: bool,
    #[arg(long)]
    overwrite: bool,
}

pub fn run(command: Command) -> Result<ExitCode> {
    match command {
        Command::Merge { shards, out } => {
            let summary = rigcal::dataset::shard::merge(&shards, &out)
                .with_context(|| format!("merging into {}", out.display()))?;
            eprintln!(
                "merged {} shards, {} frames, into {}",
                summary.shards,
                summary.frames,
                summary.out.display()
            );
        }
        Command::StripTruth {
            src,
            dst,
            overwrite,
        } => {
            let s =
                rigcal::dataset::strip::strip_truth(&src, &dst, overwrite).with_context(|| {
                    format!(
                        "stripping the ground truth of {} into {}",
                        src.display(),
                        dst.display()
                    )
                })?;
            if !s.had_ground_truth {
                eprintln!("note: {} had no ground truth already", src.display());
            }
            println!(
                "wrote {} ({} frames, {} point clouds, {} images; no ground truth, scenario, labels, EXR or glTF)",
                s.out.display(),
                s.frames,
                s.scans,
                s.images
            );
        }
        Command::ImportBag(a) => import_bag(a)?,
        Command::ExportBag {
            dir,
            out,
            calibration,
        } => {
            let s =
                bag::export::export_bag(&dir, &out, calibration.as_deref()).with_context(|| {
                    format!("exporting {} as the bag {}", dir.display(), out.display())
                })?;
            for (topic, n) in &s.messages {
                println!("{topic}: {n} messages");
            }
            println!(
                "wrote {} ({} frames; /tf_static: {}{}) and {}",
                s.bag.display(),
                s.frames,
                if s.truth {
                    "ground truth"
                } else {
                    "nominal rig (no ground truth)"
                },
                if s.calibrated {
                    " + calibrated tree (*_calibrated)"
                } else {
                    ""
                },
                s.capture_log.display()
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn import_bag(a: ImportBagArgs) -> Result<()> {
    let mut topics = Vec::new();
    for t in &a.topics {
        let Some((sensor, topic)) = t.split_once('=') else {
            anyhow::bail!(
                "--topic {t:?}: expected SENSOR=TOPIC (e.g. lidar_left=/lidar_left/points)"
            );
        };
        topics.push((sensor.to_string(), topic.to_string()));
    }
    let opts = bag::import::ImportOptions {
        bag: a.bag.clone(),
        capture_log: a.capture_log,
        nominal: a.nominal,
        out: a.out.clone(),
        topics,
        nominal_from_bag: a.nominal_from_bag,
        overwrite: a.overwrite,
    };
    let s = bag::import::import_bag(&opts).with_context(|| {
        format!(
            "importing the bag {} into {}",
            a.bag.display(),
            a.out.display()
        )
    })?;
    for note in &s.notes {
        eprintln!("note: {note}");
    }
    if s.no_return > 0 {
        eprintln!(
            "note: {} points with a NaN or infinite coordinate (no return) left out",
            s.no_return
        );
    }
    for (sensor, topic, n) in &s.topics {
        println!("{sensor}: {topic} ({n} messages kept)");
    }
    println!(
        "wrote {} ({} frames; no ground truth)",
        s.out.display(),
        s.frames
    );
    Ok(())
}
