//! The committed glTF assets and generated rigs (`assets/scenarios/<rig>.toml`) are exactly what the code
//! generates (regenerate with `cargo run -- assets --out assets`), and glTF files made elsewhere load as clutter.

use std::path::Path;

use rigcal::scenario::LoadedScenario;
use rigcal::scene::{build::SceneBuilder, gltf_io, models};

#[test]
fn committed_assets_match_the_generator() {
    let dims = LoadedScenario::load("paper").unwrap().scenario.targets;
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets");
    for (rel, bytes) in models::asset_files(&dims).unwrap() {
        let committed =
            std::fs::read(root.join(&rel)).unwrap_or_else(|e| panic!("assets/{rel}: {e}"));
        assert!(
            committed == bytes,
            "assets/{rel} is stale: run `cargo run -- assets --out assets` and commit the result"
        );
        // And every asset reads back as a scene with NIR reflectivities on its materials.
        let scene = gltf_io::read_glb(&committed, &rel).unwrap();
        assert!(scene.triangle_count() > 0);
        assert!(scene.materials.iter().all(|m| m.nir_reflectivity > 0.0));
    }
}

#[test]
fn committed_rigs_match_the_generator() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios");
    let rigs = rigcal::scenario::rigs::generated();
    assert!(rigs.len() >= 3);
    for (file, text) in rigs {
        let committed = std::fs::read_to_string(root.join(file))
            .unwrap_or_else(|e| panic!("assets/scenarios/{file}: {e}"));
        assert!(
            committed == text,
            "assets/scenarios/{file} is stale: run `cargo run -- assets --out assets` and commit the result"
        );
        // And it loads by name, like the presets.
        let name = file.trim_end_matches(".toml");
        let loaded = LoadedScenario::load(name).unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(loaded.scenario.name, name);
    }
}

/// A y-up glTF written by "another tool": a 1 m cube as JSON with an embedded base64 buffer, no extras.
const FOREIGN_CUBE: &str = r#"{
 "asset": {"version": "2.0", "generator": "hand-written"},
 "scene": 0, "scenes": [{"nodes": [0]}],
 "nodes": [{"mesh": 0, "translation": [0.0, 0.5, 0.0]}],
 "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
 "buffers": [{"byteLength": 48, "uri": "data:application/octet-stream;base64,AAAAvwAAAL8AAAA/AAAAPwAAAL8AAAA/AAAAPwAAAD8AAAA/AAAAvwAAAD8AAAA/"},
             {"byteLength": 12, "uri": "data:application/octet-stream;base64,AAABAAIAAAACAAMA"}],
 "bufferViews": [{"buffer": 0, "byteLength": 48}, {"buffer": 1, "byteLength": 12}],
 "accessors": [{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [-0.5,-0.5,0.5], "max": [0.5,0.5,0.5]},
               {"bufferView": 1, "componentType": 5123, "count": 6, "type": "SCALAR"}]
}"#;

#[test]
fn a_foreign_y_up_gltf_loads_upright_as_clutter() {
    let scene = gltf_io::read_glb(FOREIGN_CUBE.as_bytes(), "cube.gltf").unwrap();
    let tris = scene.world_triangles();
    assert_eq!(tris.len(), 2);
    // The quad sits at glTF z = +0.5 (towards the viewer) and y ∈ [0, 1] (up) ⇒ vehicle y = −0.5, z ∈ [0, 1].
    for t in &tris {
        for v in t.vertices {
            assert!((v.y + 0.5).abs() < 1e-6, "{v:?}");
            assert!(v.z >= -1e-6 && v.z <= 1.0 + 1e-6, "{v:?}");
        }
    }
    // No extras ⇒ the default NIR reflectivity.
    assert_eq!(
        scene.materials[0].nir_reflectivity,
        gltf_io::DEFAULT_NIR_REFLECTIVITY
    );

    // And a scenario may name it by path.
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join("cube.gltf"), FOREIGN_CUBE).unwrap();
    let mut src = String::from_utf8(
        std::fs::read(Path::new(env!("CARGO_MANIFEST_DIR")).join("assets/scenarios/small.toml"))
            .unwrap(),
    )
    .unwrap();
    src = src.replacen("model = \"builtin:wall\"", "model = \"cube.gltf\"", 1);
    let path = tmp.path().join("s.toml");
    std::fs::write(&path, src).unwrap();
    let loaded = LoadedScenario::load(path.to_str().unwrap()).unwrap();
    let b = SceneBuilder::new(&loaded).unwrap();
    assert!(b
        .frame(0)
        .unwrap()
        .objects
        .iter()
        .any(|o| o.primitives.len() == 1 && o.primitives[0].indices.len() == 6));
}
