//! Reading and writing scenes as binary glTF (GLB).
//!
//! glTF is y-up; rigcal's vehicle frame is z-up (DIN 70000). Every GLB rigcal writes has one root node,
//! `vehicle_frame`, whose matrix is [`GLTF_FROM_VEHICLE`] (a −90° turn about x); the coordinates of every node
//! below it are in the vehicle frame. [`read_glb`] applies the inverse to whatever it reads, so a standard
//! y-up model loads upright. rigcal-specific data rides in glTF `extras`:
//! * material: `{"nir_reflectivity": 0.85}` — Lambertian reflectivity at 905 nm (default
//!   [`DEFAULT_NIR_REFLECTIVITY`] when absent);
//! * node: `{"rigcal_target_id": 2, "rigcal_target_kind": "v_corner"}` — ground-truth labels.

use std::borrow::Cow;

use glam::{DMat3, DMat4, DVec3};
use serde_json::{json, Value};
use thiserror::Error;

use super::{Material, Primitive, Scene, SceneObject, Texture};
use crate::geometry::RigidTransform;
use crate::scenario::TargetKind;

/// NIR reflectivity given to a material that does not carry one.
pub const DEFAULT_NIR_REFLECTIVITY: f32 = 0.3;

/// `point_in_gltf = GLTF_FROM_VEHICLE * point_in_vehicle`: (x, y, z) ↦ (x, z, −y).
pub const GLTF_FROM_VEHICLE: DMat3 = DMat3::from_cols(
    DVec3::new(1.0, 0.0, 0.0),
    DVec3::new(0.0, 0.0, -1.0),
    DVec3::new(0.0, 1.0, 0.0),
);

/// Deepest node nesting [`read_glb`] reads (a root node is depth 1). Scene graphs made by modelling tools are a
/// few levels deep; a deeper one is far more likely a generated or hostile file.
pub const MAX_NODE_DEPTH: usize = 64;

/// Most triangles [`read_glb`] reads from one document, every instance of a mesh counted (a mesh listed by
/// `k` nodes is traced `k` times). 4 million triangles take ≈ 0.3 GB as the tracer's world triangles; the
/// targets and clutter rigcal ships take a few thousand.
pub const MAX_TRIANGLES: usize = 4_000_000;

#[derive(Debug, Error)]
pub enum GltfError {
    #[error("{origin}: not a readable glTF/GLB file: {source}")]
    Parse {
        origin: String,
        #[source]
        source: gltf::Error,
    },
    #[error("{origin}: {message}")]
    Unsupported { origin: String, message: String },
    /// The node hierarchy is not a set of disjoint trees (glTF 2.0, "Nodes and Hierarchy").
    #[error("{origin}: nodes[{node}] ({name:?}): {message}; the node hierarchy must be a set of trees (each node at most one parent, no cycles)")]
    Hierarchy {
        origin: String,
        node: usize,
        name: String,
        message: String,
    },
    #[error("{origin}: nodes[{node}] ({name:?}) is nested {depth} levels deep; at most {max} levels are read (MAX_NODE_DEPTH)")]
    TooDeep {
        origin: String,
        node: usize,
        name: String,
        depth: usize,
        max: usize,
    },
    #[error("{origin}: meshes[{mesh}] ({name:?}) of nodes[{node}] brings the scene to at least {triangles} triangles (every instance counted); at most {max} are read (MAX_TRIANGLES)")]
    TooManyTriangles {
        origin: String,
        mesh: usize,
        name: String,
        node: usize,
        triangles: usize,
        max: usize,
    },
    #[error("cannot encode the scene as GLB: texture {name} holds {bytes} bytes, not 4 × {width} × {height}")]
    TextureSize {
        name: String,
        bytes: usize,
        width: u32,
        height: u32,
    },
    #[error("cannot encode the scene as GLB: texture {name}: {source}")]
    TexturePng {
        name: String,
        source: Box<image::ImageError>,
    },
    #[error("cannot encode the scene as GLB: {0}")]
    Json(#[from] serde_json::Error),
    #[error("cannot encode the scene as GLB: {0}")]
    Glb(#[from] gltf::Error),
}

/// Accumulates the binary chunk with 4-byte aligned buffer views.
#[derive(Default)]
struct BinBuilder {
    bin: Vec<u8>,
    views: Vec<Value>,
    accessors: Vec<Value>,
}

impl BinBuilder {
    fn view(&mut self, bytes: &[u8], target: Option<u32>) -> usize {
        while self.bin.len() % 4 != 0 {
            self.bin.push(0);
        }
        let mut v = json!({"buffer": 0, "byteOffset": self.bin.len(), "byteLength": bytes.len()});
        if let Some(t) = target {
            v["target"] = json!(t);
        }
        self.bin.extend_from_slice(bytes);
        self.views.push(v);
        self.views.len() - 1
    }

    fn floats<const N: usize>(
        &mut self,
        data: &[[f32; N]],
        kind: &str,
        with_bounds: bool,
    ) -> usize {
        let bytes: Vec<u8> = data
            .iter()
            .flatten()
            .flat_map(|f| f.to_le_bytes())
            .collect();
        let view = self.view(&bytes, Some(34962));
        let mut acc =
            json!({"bufferView": view, "componentType": 5126, "count": data.len(), "type": kind});
        if with_bounds && !data.is_empty() {
            let mut lo = [f32::INFINITY; N];
            let mut hi = [f32::NEG_INFINITY; N];
            for v in data {
                for i in 0..N {
                    lo[i] = lo[i].min(v[i]);
                    hi[i] = hi[i].max(v[i]);
                }
            }
            acc["min"] = json!(lo.to_vec());
            acc["max"] = json!(hi.to_vec());
        }
        self.accessors.push(acc);
        self.accessors.len() - 1
    }

    fn indices(&mut self, data: &[u32]) -> usize {
        let bytes: Vec<u8> = data.iter().flat_map(|i| i.to_le_bytes()).collect();
        let view = self.view(&bytes, Some(34963));
        self.accessors
            .push(json!({"bufferView": view, "componentType": 5125, "count": data.len(), "type": "SCALAR"}));
        self.accessors.len() - 1
    }
}

fn round6(v: f64) -> f64 {
    // Keeps the JSON stable and short; 1 µm / 1e-6 rad is far below anything rigcal measures.
    (v * 1e9).round() / 1e9
}

/// Encodes a scene as GLB. The output depends only on the scene (byte-identical for equal scenes).
pub fn write_glb(scene: &Scene) -> Result<Vec<u8>, GltfError> {
    let mut bin = BinBuilder::default();
    let mut images = Vec::new();
    for tex in &scene.textures {
        let img = image::RgbaImage::from_raw(tex.width, tex.height, tex.rgba8.clone()).ok_or_else(
            || GltfError::TextureSize {
                name: tex.name.clone(),
                bytes: tex.rgba8.len(),
                width: tex.width,
                height: tex.height,
            },
        )?;
        let mut png = Vec::new();
        img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|source| GltfError::TexturePng {
                name: tex.name.clone(),
                source: Box::new(source),
            })?;
        let view = bin.view(&png, None);
        images.push(json!({"bufferView": view, "mimeType": "image/png", "name": tex.name}));
    }
    let textures: Vec<Value> = (0..scene.textures.len())
        .map(|i| json!({"source": i, "sampler": 0}))
        .collect();
    let materials: Vec<Value> = scene
        .materials
        .iter()
        .map(|m| {
            let mut pbr = json!({
                "baseColorFactor": m.base_color,
                "metallicFactor": m.metallic,
                "roughnessFactor": m.roughness,
            });
            if let Some(t) = m.base_color_texture {
                pbr["baseColorTexture"] = json!({"index": t});
            }
            json!({
                "name": m.name,
                "pbrMetallicRoughness": pbr,
                "doubleSided": m.double_sided,
                "extras": {"nir_reflectivity": m.nir_reflectivity},
            })
        })
        .collect();
    let mut meshes = Vec::new();
    let mut nodes = vec![Value::Null];
    for obj in &scene.objects {
        let mut prims = Vec::new();
        for p in &obj.primitives {
            let mut attrs = json!({"POSITION": bin.floats(&p.positions, "VEC3", true)});
            if !p.normals.is_empty() {
                attrs["NORMAL"] = json!(bin.floats(&p.normals, "VEC3", false));
            }
            if !p.uvs.is_empty() {
                attrs["TEXCOORD_0"] = json!(bin.floats(&p.uvs, "VEC2", false));
            }
            let idx = bin.indices(&p.indices);
            prims.push(
                json!({"attributes": attrs, "indices": idx, "material": p.material, "mode": 4}),
            );
        }
        meshes.push(json!({"name": obj.name, "primitives": prims}));
        let mut node = json!({
            "name": obj.name,
            "mesh": meshes.len() - 1,
            "matrix": obj.vehicle_from_object.to_cols_array_4x4().map(round6).to_vec(),
        });
        if obj.target_id != 0 {
            node["extras"] = json!({
                "rigcal_target_id": obj.target_id,
                "rigcal_target_kind": obj.target_kind.map(TargetKind::as_str),
            });
        }
        nodes.push(node);
    }
    let root_matrix = RigidTransform::new(GLTF_FROM_VEHICLE, DVec3::ZERO).to_cols_array_4x4();
    nodes[0] = json!({
        "name": "vehicle_frame",
        "matrix": root_matrix.to_vec(),
        "children": (1..nodes.len()).collect::<Vec<_>>(),
    });
    while bin.bin.len() % 4 != 0 {
        bin.bin.push(0);
    }
    let mut doc = json!({
        "asset": {"version": "2.0", "generator": concat!("rigcal ", env!("CARGO_PKG_VERSION"))},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": nodes,
        "meshes": meshes,
        "materials": materials,
        "buffers": [{"byteLength": bin.bin.len()}],
        "bufferViews": bin.views,
        "accessors": bin.accessors,
    });
    if !images.is_empty() {
        doc["images"] = json!(images);
        doc["textures"] = json!(textures);
        // Nearest-free: linear filtering with mipmaps, repeat wrapping (the glTF defaults, spelled out).
        doc["samplers"] =
            json!([{"magFilter": 9729, "minFilter": 9987, "wrapS": 10497, "wrapT": 10497}]);
    }
    let mut json_bytes = serde_json::to_vec(&doc)?;
    while json_bytes.len() % 4 != 0 {
        json_bytes.push(b' ');
    }
    let glb = gltf::binary::Glb {
        header: gltf::binary::Header {
            magic: *b"glTF",
            version: 2,
            length: (12 + 8 + json_bytes.len() + 8 + bin.bin.len()) as u32,
        },
        json: Cow::Owned(json_bytes),
        bin: Some(Cow::Owned(bin.bin)),
    };
    Ok(glb.to_vec()?)
}

/// Length of the GLB header (magic, version, length).
const GLB_HEADER_BYTES: usize = 12;

/// A GLB's header length must cover the header itself and no more than the file: gltf 1.4 subtracts the
/// header size from it unchecked (a panic with overflow checks on, found by fuzzing: `tests/corpus/gltf/
/// glb-length-below-header.glb`). JSON glTF (no `glTF` magic) is left to the parser.
fn check_glb_header(bytes: &[u8], origin: &str) -> Result<(), GltfError> {
    if bytes.len() < GLB_HEADER_BYTES || &bytes[..4] != b"glTF" {
        return Ok(());
    }
    let length = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize;
    if length < GLB_HEADER_BYTES || length > bytes.len() {
        return Err(GltfError::Unsupported {
            origin: origin.to_string(),
            message: format!(
                "the GLB header's `length` is {length} bytes; it must lie in [{GLB_HEADER_BYTES}, {}] (the \
                 header itself up to the file's size)",
                bytes.len()
            ),
        });
    }
    Ok(())
}

/// Every buffer and image must be embedded, and every mesh primitive's `POSITION` must name an accessor that
/// exists: gltf 1.4's validator indexes the accessor list with it unchecked (a panic, found by fuzzing: `tests/corpus/gltf/
/// position-accessor-out-of-range.gltf`). Read without validation first, and say which primitive.
fn check_position_accessors(bytes: &[u8], origin: &str) -> Result<(), GltfError> {
    let doc =
        gltf::Gltf::from_slice_without_validation(bytes).map_err(|source| GltfError::Parse {
            origin: origin.to_string(),
            source,
        })?;
    let root = doc.document.as_json();
    // Only embedded data is read. A relative URI is refused here: gltf 1.4 percent-decodes it with an
    // `unwrap()` (a panic on bytes that are not UTF-8, found by fuzzing: `tests/corpus/gltf/
    // relative-uri-not-utf8.gltf`).
    let uris = root
        .buffers
        .iter()
        .enumerate()
        .map(|(i, b)| (format!("buffers[{i}].uri"), b.uri.as_deref()))
        .chain(
            root.images
                .iter()
                .enumerate()
                .map(|(i, im)| (format!("images[{i}].uri"), im.uri.as_deref())),
        );
    for (field, uri) in uris {
        if let Some(uri) = uri {
            if !uri.starts_with("data:") {
                return Err(GltfError::Unsupported {
                    origin: origin.to_string(),
                    message: format!(
                        "{field} refers to another file ({:?}); only embedded data (the GLB's BIN chunk or a \
                         `data:` URI) is read",
                        uri.chars().take(64).collect::<String>()
                    ),
                });
            }
        }
    }
    let accessors = root.accessors.len();
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, prim) in mesh.primitives.iter().enumerate() {
            let position = prim.attributes.iter().find(|(k, _)| {
                matches!(
                    k,
                    gltf::json::validation::Checked::Valid(gltf::Semantic::Positions)
                )
            });
            if let Some((_, index)) = position {
                if index.value() >= accessors {
                    return Err(GltfError::Unsupported {
                        origin: origin.to_string(),
                        message: format!(
                            "meshes[{m}].primitives[{p}].attributes.POSITION is accessor {}; it must lie in \
                             [0, {accessors}) (the file has {accessors} accessors)",
                            index.value()
                        ),
                    });
                }
            }
        }
    }
    Ok(())
}

/// The component types and shapes glTF 2.0 allows for what is read of a primitive ("Meshes", the attribute
/// table): gltf 1.4's readers reach `unreachable!()` on any other (a panic, found by fuzzing: `tests/corpus/
/// gltf/texcoord-of-u32.glb`).
fn check_accessor_types(
    prim: &gltf::mesh::Primitive,
    mesh: usize,
    origin: &str,
) -> Result<(), GltfError> {
    use gltf::accessor::{DataType, Dimensions};
    use gltf::Semantic;
    let p = prim.index();
    let check = |what: &str,
                 accessor: Option<gltf::Accessor>,
                 types: &[DataType],
                 dims: Dimensions|
     -> Result<(), GltfError> {
        let Some(a) = accessor else { return Ok(()) };
        if types.contains(&a.data_type()) && a.dimensions() == dims {
            return check_accessor_extent(
                &a,
                &format!("meshes[{mesh}].primitives[{p}].{what}"),
                origin,
            );
        }
        Err(GltfError::Unsupported {
            origin: origin.to_string(),
            message: format!(
                "meshes[{mesh}].primitives[{p}].{what} is accessor {} of {:?} {:?}; glTF 2.0 allows {dims:?} of \
                 {types:?}",
                a.index(),
                a.dimensions(),
                a.data_type()
            ),
        })
    };
    let vec3 = [DataType::F32];
    check(
        "attributes.POSITION",
        prim.get(&Semantic::Positions),
        &vec3,
        Dimensions::Vec3,
    )?;
    check(
        "attributes.NORMAL",
        prim.get(&Semantic::Normals),
        &vec3,
        Dimensions::Vec3,
    )?;
    check(
        "attributes.TEXCOORD_0",
        prim.get(&Semantic::TexCoords(0)),
        &[DataType::U8, DataType::U16, DataType::F32],
        Dimensions::Vec2,
    )?;
    check(
        "indices",
        prim.indices(),
        &[DataType::U8, DataType::U16, DataType::U32],
        Dimensions::Scalar,
    )
}

/// An accessor gltf 1.4 reads without checking: at least one element (it computes `count - 1`), not sparse,
/// a stride no smaller than an element, and every element inside its buffer view (found by fuzzing: an
/// accessor of count 0 underflows; the case found, `tests/corpus/gltf/accessor-past-its-view.glb`, also had one
/// running past its view).
fn check_accessor_extent(a: &gltf::Accessor, what: &str, origin: &str) -> Result<(), GltfError> {
    let fail = |message: String| GltfError::Unsupported {
        origin: origin.to_string(),
        message: format!("{what} (accessor {}) {message}", a.index()),
    };
    if a.count() == 0 {
        return Err(fail(
            "has count 0; it must hold at least one element".into(),
        ));
    }
    if a.sparse().is_some() {
        return Err(fail("is sparse; sparse accessors are not read".into()));
    }
    let Some(view) = a.view() else {
        return Ok(());
    };
    let size = a.size();
    let stride = view.stride().unwrap_or(size);
    if stride < size {
        return Err(fail(format!(
            "has a byte stride of {stride}, below its element size {size}"
        )));
    }
    let end = stride
        .checked_mul(a.count() - 1)
        .and_then(|n| n.checked_add(a.offset()))
        .and_then(|n| n.checked_add(size));
    match end {
        Some(end) if end <= view.length() => Ok(()),
        _ => Err(fail(format!(
            "runs past its buffer view of {} bytes ({} elements of {size} bytes, stride {stride}, offset {})",
            view.length(),
            a.count(),
            a.offset()
        ))),
    }
}

fn extras_json(e: &gltf::json::Extras) -> Option<Value> {
    e.as_ref()
        .and_then(|raw| serde_json::from_str(raw.get()).ok())
}

/// Decodes a glTF/GLB document (embedded buffers and images only) into a [`Scene`] in the vehicle frame.
/// `origin` names the source in errors.
pub fn read_glb(bytes: &[u8], origin: &str) -> Result<Scene, GltfError> {
    check_glb_header(bytes, origin)?;
    check_position_accessors(bytes, origin)?;
    let (doc, buffers, images) = gltf::import_slice(bytes).map_err(|source| GltfError::Parse {
        origin: origin.to_string(),
        source,
    })?;
    let mut scene = Scene {
        textures: read_textures(&doc, &images, origin)?,
        materials: read_materials(&doc),
        ..Scene::default()
    };
    let default_material = scene.materials.len();
    let mut needs_default = false;
    let vehicle_from_gltf = DMat4::from_mat3(GLTF_FROM_VEHICLE.transpose());
    let Some(gscene) = doc.default_scene().or_else(|| doc.scenes().next()) else {
        return Ok(scene);
    };
    // Depth first from an explicit stack. Every node is entered at most once (`parent` records who listed it),
    // so a node that lists itself or an ancestor, or a node with two parents, is an error, not an endless or
    // exponential walk; the depth and the triangle count are bounded as well.
    let node_name = |n: &gltf::Node| n.name().unwrap_or("").to_string();
    let mut parent: Vec<Option<Parent>> = vec![None; doc.nodes().len()];
    let mut stack: Vec<(gltf::Node, DMat4, usize)> = Vec::new();
    for n in gscene.nodes() {
        if parent[n.index()].is_some() {
            return Err(GltfError::Hierarchy {
                origin: origin.to_string(),
                node: n.index(),
                name: node_name(&n),
                message: "is listed twice among the scene's root nodes".into(),
            });
        }
        parent[n.index()] = Some(Parent::Scene);
        stack.push((n, vehicle_from_gltf, 1));
    }
    let mut triangles = 0usize;
    while let Some((node, parent_world, depth)) = stack.pop() {
        if depth > MAX_NODE_DEPTH {
            return Err(GltfError::TooDeep {
                origin: origin.to_string(),
                node: node.index(),
                name: node_name(&node),
                depth,
                max: MAX_NODE_DEPTH,
            });
        }
        let local = glam::Mat4::from_cols_array_2d(&node.transform().matrix()).as_dmat4();
        let world = parent_world * local;
        for child in node.children() {
            let c = child.index();
            let hierarchy = |message: String| GltfError::Hierarchy {
                origin: origin.to_string(),
                node: node.index(),
                name: node_name(&node),
                message,
            };
            if c == node.index() {
                return Err(hierarchy("lists itself as a child".into()));
            }
            if is_ancestor(c, node.index(), &parent) {
                return Err(hierarchy(format!(
                    "lists nodes[{c}] ({:?}), its own ancestor, as a child",
                    node_name(&child)
                )));
            }
            match parent[c] {
                Some(Parent::Scene) => {
                    return Err(hierarchy(format!(
                        "lists nodes[{c}] ({:?}) as a child, which the scene lists as a root node",
                        node_name(&child)
                    )))
                }
                Some(Parent::Node(p)) => {
                    return Err(hierarchy(format!(
                        "lists nodes[{c}] ({:?}) as a child, which nodes[{p}] lists too",
                        node_name(&child)
                    )))
                }
                None => {}
            }
            parent[c] = Some(Parent::Node(node.index()));
            stack.push((child, world, depth + 1));
        }
        let Some(mesh) = node.mesh() else { continue };
        let (pose, bake) = rigid_or_bake(&world);
        let mut primitives = Vec::new();
        let ctx = PrimitiveCtx {
            buffers: &buffers,
            node: node.index(),
            bake,
            default_material,
            origin,
        };
        for prim in mesh.primitives() {
            if let Some(p) = read_primitive(&prim, &mesh, &ctx, &mut triangles, &mut needs_default)?
            {
                primitives.push(p);
            }
        }
        let extras = extras_json(node.extras());
        let target_id = extras
            .as_ref()
            .and_then(|v| v.get("rigcal_target_id").and_then(Value::as_u64))
            .unwrap_or(0) as u32;
        let target_kind = extras
            .as_ref()
            .and_then(|v| v.get("rigcal_target_kind").cloned())
            .and_then(|k| serde_json::from_value::<TargetKind>(k).ok());
        scene.objects.push(SceneObject {
            name: node.name().or(mesh.name()).unwrap_or("").to_string(),
            target_id,
            target_kind,
            vehicle_from_object: pose,
            primitives,
        });
    }
    // Nodes were visited depth-first from a stack; restore document order for a stable scene.
    scene.objects.reverse();
    if needs_default {
        scene.materials.push(Material {
            name: "default".into(),
            base_color: [0.8, 0.8, 0.8, 1.0],
            metallic: 0.0,
            roughness: 0.5,
            base_color_texture: None,
            nir_reflectivity: DEFAULT_NIR_REFLECTIVITY,
            double_sided: false,
        });
    }
    Ok(scene)
}

/// The document's images as RGBA8 textures, named as the document names them.
fn read_textures(
    doc: &gltf::Document,
    images: &[gltf::image::Data],
    origin: &str,
) -> Result<Vec<Texture>, GltfError> {
    let mut textures = Vec::with_capacity(images.len());
    for img in images {
        use gltf::image::Format;
        let px = img.width as usize * img.height as usize;
        let rgba8 = match img.format {
            Format::R8G8B8A8 => img.pixels.clone(),
            Format::R8G8B8 => img
                .pixels
                .chunks_exact(3)
                .flat_map(|c| [c[0], c[1], c[2], 255])
                .collect(),
            Format::R8 => img.pixels.iter().flat_map(|&g| [g, g, g, 255]).collect(),
            Format::R8G8 => img
                .pixels
                .chunks_exact(2)
                .flat_map(|c| [c[0], c[0], c[0], c[1]])
                .collect(),
            other => {
                return Err(GltfError::Unsupported {
                    origin: origin.to_string(),
                    message: format!("texture format {other:?} is not supported (use 8-bit PNG)"),
                })
            }
        };
        debug_assert_eq!(rgba8.len(), px * 4);
        textures.push(Texture {
            name: String::new(),
            width: img.width,
            height: img.height,
            rgba8,
        });
    }
    for img in doc.images() {
        if let Some(tex) = textures.get_mut(img.index()) {
            tex.name = img.name().unwrap_or("").to_string();
        }
    }
    Ok(textures)
}

/// The document's materials, with their NIR reflectivity from `extras` (the default where none is given).
fn read_materials(doc: &gltf::Document) -> Vec<Material> {
    // Texture index in glTF is a `textures[]` entry; map it to its image.
    let tex_to_image: Vec<usize> = doc.textures().map(|t| t.source().index()).collect();
    let mut materials = Vec::new();
    for m in doc.materials() {
        let pbr = m.pbr_metallic_roughness();
        let nir = extras_json(m.extras())
            .and_then(|v| v.get("nir_reflectivity").and_then(Value::as_f64))
            .map(|v| v as f32)
            .unwrap_or(DEFAULT_NIR_REFLECTIVITY);
        materials.push(Material {
            name: m.name().unwrap_or("").to_string(),
            base_color: pbr.base_color_factor(),
            metallic: pbr.metallic_factor(),
            roughness: pbr.roughness_factor(),
            base_color_texture: pbr
                .base_color_texture()
                .and_then(|t| tex_to_image.get(t.texture().index()).copied()),
            nir_reflectivity: nir,
            double_sided: m.double_sided(),
        });
    }
    materials
}

/// Where a primitive is read from, and what reading it counts.
struct PrimitiveCtx<'a> {
    buffers: &'a [gltf::buffer::Data],
    node: usize,
    /// The node's world transform when it is not rigid (baked into the vertices), `None` when it is.
    bake: Option<DMat4>,
    default_material: usize,
    origin: &'a str,
}

/// One triangle primitive of `mesh`, transformed by `ctx.bake`; `None` for another mode or no positions.
/// `triangles` counts the scene's triangles from the accessors' declared counts, before anything is read;
/// `needs_default` is set when the primitive has no material.
fn read_primitive(
    prim: &gltf::Primitive,
    mesh: &gltf::Mesh,
    ctx: &PrimitiveCtx<'_>,
    triangles: &mut usize,
    needs_default: &mut bool,
) -> Result<Option<Primitive>, GltfError> {
    let PrimitiveCtx {
        buffers,
        node,
        bake,
        default_material,
        origin,
    } = *ctx;
    if prim.mode() != gltf::mesh::Mode::Triangles {
        return Ok(None);
    }
    // Counted from the accessors' declared counts, before anything is read.
    let declared = prim
        .indices()
        .or_else(|| prim.get(&gltf::Semantic::Positions))
        .map_or(0, |a| a.count() / 3);
    *triangles = triangles.saturating_add(declared);
    if *triangles > MAX_TRIANGLES {
        return Err(GltfError::TooManyTriangles {
            origin: origin.to_string(),
            mesh: mesh.index(),
            name: mesh.name().unwrap_or("").to_string(),
            node,
            triangles: *triangles,
            max: MAX_TRIANGLES,
        });
    }
    check_accessor_types(prim, mesh.index(), origin)?;
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| &d.0[..]));
    let Some(positions) = reader.read_positions() else {
        return Ok(None);
    };
    let mut positions: Vec<[f32; 3]> = positions.collect();
    let mut normals: Vec<[f32; 3]> = reader
        .read_normals()
        .map(|n| n.collect())
        .unwrap_or_default();
    let uvs: Vec<[f32; 2]> = reader
        .read_tex_coords(0)
        .map(|t| t.into_f32().collect())
        .unwrap_or_default();
    let indices: Vec<u32> = match reader.read_indices() {
        Some(i) => i.into_u32().collect(),
        None => (0..positions.len() as u32).collect(),
    };
    if indices.iter().any(|&i| i as usize >= positions.len()) {
        return Err(GltfError::Unsupported {
            origin: origin.to_string(),
            message: format!(
                "mesh {:?} has an index out of range",
                mesh.name().unwrap_or("")
            ),
        });
    }
    if let Some(m) = bake {
        let nm = DMat3::from_mat4(m).inverse().transpose();
        for p in &mut positions {
            *p = m
                .transform_point3(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64))
                .as_vec3()
                .to_array();
        }
        for n in &mut normals {
            *n = (nm * DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64))
                .normalize_or_zero()
                .as_vec3()
                .to_array();
        }
    }
    let material = match prim.material().index() {
        Some(i) => i,
        None => {
            *needs_default = true;
            default_material
        }
    };
    Ok(Some(Primitive {
        positions,
        normals,
        uvs,
        indices,
        material,
    }))
}

/// Who lists a node: the scene (a root node) or another node.
#[derive(Debug, Clone, Copy)]
enum Parent {
    Scene,
    Node(usize),
}

/// Whether `candidate` is `node` or one of its ancestors along the recorded `parent` links. The walk is at
/// most [`MAX_NODE_DEPTH`] steps: deeper nodes are refused before their children are entered.
fn is_ancestor(candidate: usize, node: usize, parent: &[Option<Parent>]) -> bool {
    let mut at = node;
    for _ in 0..=MAX_NODE_DEPTH {
        if at == candidate {
            return true;
        }
        match parent.get(at).copied().flatten() {
            Some(Parent::Node(p)) => at = p,
            _ => return false,
        }
    }
    false
}

/// Splits a node's world matrix into a rigid pose (if it is one) or a matrix to bake into the vertices.
fn rigid_or_bake(m: &DMat4) -> (RigidTransform, Option<DMat4>) {
    let r = DMat3::from_mat4(*m);
    let rtr = r.transpose() * r;
    let rigid = rtr.abs_diff_eq(DMat3::IDENTITY, 1e-5)
        && r.determinant() > 0.0
        && m.row(3).abs_diff_eq(glam::DVec4::W, 1e-9);
    if rigid {
        (RigidTransform::new(r, m.w_axis.truncate()), None)
    } else {
        (RigidTransform::IDENTITY, Some(*m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::models;

    fn sample_scene() -> Scene {
        let dims = crate::scenario::LoadedScenario::load("paper")
            .unwrap()
            .scenario;
        let mut s = Scene::default();
        s.append(
            models::ground(&dims.ground),
            RigidTransform::IDENTITY,
            0,
            None,
        );
        s.append(
            models::v_corner_target(&dims.targets.v_corner),
            RigidTransform::from_rpy(DVec3::new(10.0, -0.8, 0.0), 0.0, 0.0, 3.1),
            2,
            Some(TargetKind::VCorner),
        );
        s.append(
            models::builtin_clutter("boxcar").unwrap(),
            RigidTransform::from_rpy(DVec3::new(20.0, -9.0, 0.0), 0.0, 0.0, 1.2),
            0,
            None,
        );
        s
    }

    #[test]
    fn glb_round_trip_keeps_geometry_materials_and_labels() {
        let s = sample_scene();
        let bytes = write_glb(&s).unwrap();
        let back = read_glb(&bytes, "test.glb").unwrap();
        assert_eq!(back.objects.len(), s.objects.len());
        assert_eq!(back.materials.len(), s.materials.len());
        assert_eq!(back.textures, s.textures);
        for (a, b) in s.materials.iter().zip(&back.materials) {
            assert_eq!(a.nir_reflectivity, b.nir_reflectivity);
            assert_eq!(a.base_color_texture, b.base_color_texture);
        }
        let (ta, tb) = (s.world_triangles(), back.world_triangles());
        assert_eq!(ta.len(), tb.len());
        for (a, b) in ta.iter().zip(&tb) {
            assert_eq!(a.target_id, b.target_id);
            for k in 0..3 {
                assert!(
                    (a.vertices[k] - b.vertices[k]).length() < 1e-5,
                    "{a:?} vs {b:?}"
                );
            }
        }
        assert_eq!(back.objects[1].target_kind, Some(TargetKind::VCorner));
    }

    #[test]
    fn glb_is_deterministic_and_y_up() {
        let s = sample_scene();
        assert_eq!(write_glb(&s).unwrap(), write_glb(&s).unwrap());
        // The root node turns the vehicle frame's z (up) into glTF's y (up).
        assert!((GLTF_FROM_VEHICLE * DVec3::Z).abs_diff_eq(DVec3::Y, 1e-15));
        assert!((GLTF_FROM_VEHICLE.determinant() - 1.0).abs() < 1e-15);
    }

    /// A glTF document: the 2-triangle square of `FOREIGN_SQUARE`'s buffers, `nodes` as given (each a JSON
    /// object), the scene's roots `roots`, and the index accessor's declared `count`.
    fn doc(nodes: &str, roots: &str, index_count: usize) -> String {
        format!(
            r#"{{"asset": {{"version": "2.0"}}, "scene": 0, "scenes": [{{"nodes": {roots}}}],
 "nodes": {nodes},
 "meshes": [{{"name": "square", "primitives": [{{"attributes": {{"POSITION": 0}}, "indices": 1}}]}}],
 "buffers": [{{"byteLength": 48, "uri": "data:application/octet-stream;base64,AAAAvwAAAL8AAAA/AAAAPwAAAL8AAAA/AAAAPwAAAD8AAAA/AAAAvwAAAD8AAAA/"}},
             {{"byteLength": 12, "uri": "data:application/octet-stream;base64,AAABAAIAAAACAAMA"}}],
 "bufferViews": [{{"buffer": 0, "byteLength": 48}}, {{"buffer": 1, "byteLength": 12}}],
 "accessors": [{{"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [-0.5,-0.5,0.5], "max": [0.5,0.5,0.5]}},
               {{"bufferView": 1, "componentType": 5123, "count": {index_count}, "type": "SCALAR"}}]}}"#
        )
    }

    fn load_err(gltf: &str) -> String {
        read_glb(gltf.as_bytes(), "hostile.gltf")
            .unwrap_err()
            .to_string()
    }

    fn assert_mentions(e: &str, needles: &[&str]) {
        assert!(e.starts_with("hostile.gltf: "), "{e}");
        for n in needles {
            assert!(e.contains(n), "expected {n:?} in: {e}");
        }
    }

    #[test]
    fn a_well_formed_hierarchy_loads() {
        let ok = doc(
            r#"[{"name": "root", "children": [1, 2]}, {"mesh": 0}, {"children": [3]}, {"mesh": 0}]"#,
            "[0]",
            6,
        );
        let scene = read_glb(ok.as_bytes(), "ok.gltf").unwrap();
        assert_eq!(scene.triangle_count(), 4);
    }

    #[test]
    fn a_node_listing_itself_as_a_child_is_an_error_not_an_endless_loop() {
        // Was: the walk pushed the node back forever and grew past 4 GiB.
        let e = load_err(&doc(
            r#"[{"name": "loop", "mesh": 0, "children": [0]}]"#,
            "[0]",
            6,
        ));
        assert_mentions(
            &e,
            &[
                "nodes[0] (\"loop\")",
                "lists itself as a child",
                "set of trees",
            ],
        );
    }

    #[test]
    fn a_node_listing_an_ancestor_is_an_error_naming_both() {
        let e = load_err(&doc(
            r#"[{"name": "a", "children": [1]}, {"name": "b", "children": [2]}, {"name": "c", "mesh": 0, "children": [0]}]"#,
            "[0]",
            6,
        ));
        assert_mentions(
            &e,
            &[
                "nodes[2] (\"c\")",
                "lists nodes[0] (\"a\"), its own ancestor",
            ],
        );
    }

    #[test]
    fn a_node_with_two_parents_is_an_error() {
        // Not a cycle, but shared children multiply: a chain of nodes each listing the next twice is 2^depth
        // walks.
        let e = load_err(&doc(
            r#"[{"name": "a", "children": [1, 1]}, {"name": "b", "mesh": 0}]"#,
            "[0]",
            6,
        ));
        assert_mentions(
            &e,
            &[
                "nodes[0] (\"a\")",
                "nodes[1] (\"b\")",
                "which nodes[0] lists too",
            ],
        );
        let e = load_err(&doc(
            r#"[{"name": "a", "children": [1]}, {"name": "b", "mesh": 0}]"#,
            "[0, 1]",
            6,
        ));
        assert_mentions(&e, &["nodes[0]", "nodes[1] (\"b\")", "root node"]);
        let e = load_err(&doc(r#"[{"name": "a", "mesh": 0}]"#, "[0, 0]", 6));
        assert_mentions(
            &e,
            &["nodes[0]", "listed twice among the scene's root nodes"],
        );
    }

    #[test]
    fn nesting_deeper_than_the_limit_is_an_error() {
        let chain = |levels: usize| {
            let nodes: Vec<String> = (0..levels)
                .map(|i| {
                    if i + 1 < levels {
                        format!(r#"{{"name": "n{i}", "children": [{}]}}"#, i + 1)
                    } else {
                        format!(r#"{{"name": "n{i}", "mesh": 0}}"#)
                    }
                })
                .collect();
            doc(&format!("[{}]", nodes.join(",")), "[0]", 6)
        };
        assert!(read_glb(chain(MAX_NODE_DEPTH).as_bytes(), "deep.gltf").is_ok());
        let e = load_err(&chain(MAX_NODE_DEPTH + 1));
        assert_mentions(
            &e,
            &[
                &format!("nodes[{MAX_NODE_DEPTH}] (\"n{MAX_NODE_DEPTH}\")"),
                &format!("nested {} levels deep", MAX_NODE_DEPTH + 1),
                &format!("at most {MAX_NODE_DEPTH}"),
            ],
        );
    }

    #[test]
    fn more_triangles_than_the_limit_is_an_error_before_they_are_read() {
        // A declared index count: refused before the reader touches (or allocates for) the data.
        let e = load_err(&doc(
            r#"[{"name": "big", "mesh": 0}]"#,
            "[0]",
            3 * MAX_TRIANGLES + 3,
        ));
        assert_mentions(
            &e,
            &[
                "meshes[0] (\"square\") of nodes[0]",
                &format!("at least {} triangles", MAX_TRIANGLES + 1),
                &format!("at most {MAX_TRIANGLES}"),
            ],
        );
    }

    #[test]
    fn garbage_is_an_error_naming_the_source() {
        let err = read_glb(b"not a glb", "clutter/x.glb")
            .unwrap_err()
            .to_string();
        assert!(err.contains("clutter/x.glb"), "{err}");
    }
}
