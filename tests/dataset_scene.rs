//! A dataset stores its static scene once (`scene_static.glb`) and each frame's targets beside the frame
//! (`targets.glb`); `bench/frame_scene.py` joins the two into the frame's whole scene, the one the camera and
//! the lidar saw (docs/dataset.md).

mod common;

use std::path::Path;
use std::process::Command;

use common::{cannot_run, rigcal};
use glam::{Mat4, Vec3};
use rigcal::scenario::LoadedScenario;
use rigcal::scene::build::SceneBuilder;
use rigcal::scene::gltf_io::write_glb;

/// Every triangle vertex of a GLB's default scene in its root frame (node matrices applied), rounded to
/// 10 µm and sorted: two GLBs with the same geometry, however split into meshes and nodes, give the same list.
fn world_vertices(glb: &[u8]) -> Vec<[i64; 3]> {
    let (doc, buffers, _) = gltf::import_slice(glb).unwrap();
    let mut out = Vec::new();
    fn walk(
        node: gltf::Node,
        parent: Mat4,
        buffers: &[gltf::buffer::Data],
        out: &mut Vec<[i64; 3]>,
    ) {
        let world = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        if let Some(mesh) = node.mesh() {
            for prim in mesh.primitives() {
                let reader = prim.reader(|b| Some(&buffers[b.index()]));
                let positions: Vec<[f32; 3]> = reader.read_positions().unwrap().collect();
                let indices: Vec<u32> = reader.read_indices().unwrap().into_u32().collect();
                for i in indices {
                    let p = world.transform_point3(Vec3::from_array(positions[i as usize]));
                    out.push([p.x, p.y, p.z].map(|v| (f64::from(v) * 1e5).round() as i64));
                }
            }
        }
        for child in node.children() {
            walk(child, world, buffers, out);
        }
    }
    let scene = doc.default_scene().or_else(|| doc.scenes().next()).unwrap();
    for node in scene.nodes() {
        walk(node, Mat4::IDENTITY, &buffers, &mut out);
    }
    out.sort_unstable();
    out
}

fn frame_scene(dataset: &Path, frame: usize, out: &Path) -> Option<std::process::Output> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("bench/frame_scene.py");
    match Command::new("python3")
        .arg(&script)
        .arg(dataset)
        .arg(frame.to_string())
        .arg(out)
        .output()
    {
        Ok(o) => Some(o),
        Err(e) => {
            cannot_run("python", &format!("no python3 ({e}); install python3"));
            None
        }
    }
}

#[test]
fn the_static_scene_plus_a_frames_targets_is_the_frames_whole_scene() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("small");
    let o = rigcal(&[
        "generate",
        "--scenario",
        "small",
        "--sensors",
        "lidar_left,lidar_right",
        "--quiet",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The static scene once at the top, each frame's targets beside it, no whole scene per frame.
    assert!(dir.join("scene_static.glb").is_file());
    let loaded = LoadedScenario::load("small").unwrap();
    let builder = SceneBuilder::new(&loaded).unwrap();
    let static_glb = std::fs::read(dir.join("scene_static.glb")).unwrap();
    assert_eq!(static_glb, write_glb(builder.background()).unwrap());
    for (frame, fdir) in rigcal::dataset::list_frames(&dir).unwrap() {
        assert!(!fdir.join("scene.glb").exists());
        let targets = std::fs::read(fdir.join("targets.glb")).unwrap();
        assert_eq!(
            targets,
            write_glb(&builder.targets_scene(frame).unwrap()).unwrap()
        );
        // Joined by the script: the frame's whole scene, vertex for vertex, and a valid glTF.
        let out = tmp.path().join(format!("whole-{frame}.glb"));
        let Some(o) = frame_scene(&dir, frame, &out) else {
            return;
        };
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let joined = std::fs::read(&out).unwrap();
        let whole = write_glb(&builder.frame(frame).unwrap()).unwrap();
        let (a, b) = (world_vertices(&joined), world_vertices(&whole));
        assert!(!a.is_empty() && a.len() > world_vertices(&targets).len());
        assert!(a == b, "frame {frame}: {} vs {} vertices", a.len(), b.len());
        // Materials (and their NIR reflectivity) come along: as many as the two parts hold.
        let count = |glb: &[u8]| gltf::Gltf::from_slice(glb).unwrap().materials().len();
        assert_eq!(count(&joined), count(&static_glb) + count(&targets));
    }
    // A frame without its targets file is named.
    let f0 = dir.join("frames/000000/targets.glb");
    std::fs::remove_file(&f0).unwrap();
    let Some(o) = frame_scene(&dir, 0, &tmp.path().join("x.glb")) else {
        return;
    };
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("000000/targets.glb: missing"));
}
