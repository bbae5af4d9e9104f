//! Builds one frame's [`Scene`] from a scenario: ground, clutter (loaded once), and the frame's targets.

use std::path::PathBuf;

use glam::DVec3;
use thiserror::Error;

use super::{gltf_io, models, Scene};
use crate::geometry::RigidTransform;
use crate::scenario::{LoadedScenario, TargetKind, TargetPlacement};

#[derive(Debug, Error)]
pub enum SceneError {
    #[error("scenario {origin}: field `clutter[{index}].model`: no builtin model {name:?} (builtins: {builtins})")]
    UnknownBuiltin {
        origin: String,
        index: usize,
        name: String,
        builtins: String,
    },
    #[error(
        "scenario {origin}: field `clutter[{index}].model`: cannot read glTF file {path}: {source}"
    )]
    Io {
        origin: String,
        index: usize,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("scenario {origin}: field `clutter[{index}].model`: {source}")]
    Gltf {
        origin: String,
        index: usize,
        #[source]
        source: gltf_io::GltfError,
    },
    #[error("frame {0} does not exist in the scenario")]
    NoSuchFrame(usize),
}

/// A target of one frame, placed: what the labels report as ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedTarget {
    pub id: u32,
    pub kind: TargetKind,
    pub vehicle_from_target: RigidTransform,
    pub aimed_at: Option<String>,
}

/// Loads the clutter once and builds the scene of any frame.
pub struct SceneBuilder {
    loaded: LoadedScenario,
    /// Ground and clutter, shared by every frame.
    background: Scene,
}

impl SceneBuilder {
    /// Loads every clutter model (so a missing file fails before anything is written).
    pub fn new(loaded: &LoadedScenario) -> Result<Self, SceneError> {
        let s = &loaded.scenario;
        let mut background = Scene::default();
        background.append(models::ground(&s.ground), RigidTransform::IDENTITY, 0, None);
        for (index, c) in s.clutter.iter().enumerate() {
            let mut model = if let Some(name) = c.model.strip_prefix("builtin:") {
                models::builtin_clutter(name).ok_or_else(|| SceneError::UnknownBuiltin {
                    origin: loaded.origin.clone(),
                    index,
                    name: name.to_string(),
                    builtins: format!(
                        "{}, {}",
                        models::BUILTIN_CLUTTER.join(", "),
                        models::BUILTIN_SITE_NAMES
                    ),
                })?
            } else {
                let path = match &loaded.base_dir {
                    Some(dir) => dir.join(&c.model),
                    None => PathBuf::from(&c.model),
                };
                let bytes = std::fs::read(&path).map_err(|source| SceneError::Io {
                    origin: loaded.origin.clone(),
                    index,
                    path: path.clone(),
                    source,
                })?;
                gltf_io::read_glb(&bytes, &path.display().to_string()).map_err(|source| {
                    SceneError::Gltf {
                        origin: loaded.origin.clone(),
                        index,
                        source,
                    }
                })?
            };
            if let Some(r) = c.nir_reflectivity {
                for m in &mut model.materials {
                    m.nir_reflectivity = r as f32;
                }
            }
            background.append(model, c.vehicle_from_model(), 0, None);
        }
        Ok(Self {
            loaded: loaded.clone(),
            background,
        })
    }

    pub fn frame_count(&self) -> usize {
        self.loaded.scenario.frames.len()
    }

    /// The targets standing in `frame`, chessboards included, in the order of the scenario.
    pub fn targets(&self, frame: usize) -> Result<Vec<PlacedTarget>, SceneError> {
        let s = &self.loaded.scenario;
        let spec = s.frames.get(frame).ok_or(SceneError::NoSuchFrame(frame))?;
        let ground = s.ground.height_m;
        let mut out = Vec::new();
        for t in &spec.targets {
            out.push(PlacedTarget {
                id: t.id,
                kind: t.kind,
                vehicle_from_target: placement_pose(t, ground),
                aimed_at: t.aimed_at.clone(),
            });
            if let Some(board) = &t.chessboard {
                out.push(PlacedTarget {
                    id: board.id,
                    kind: TargetKind::Chessboard,
                    vehicle_from_target: RigidTransform::from_rpy(
                        DVec3::new(
                            t.position_m[0],
                            t.position_m[1],
                            ground + s.targets.chessboard.centre_height_m,
                        ),
                        0.0,
                        0.0,
                        board.yaw_deg.to_radians(),
                    ),
                    aimed_at: None,
                });
            }
        }
        Ok(out)
    }

    /// The whole scene of `frame` in the vehicle frame: [`Self::background`], then the frame's targets
    /// ([`Self::targets_scene`]'s objects, in its order).
    pub fn frame(&self, frame: usize) -> Result<Scene, SceneError> {
        let mut scene = self.background.clone();
        self.push_targets(&mut scene, frame)?;
        Ok(scene)
    }

    /// The static part of every frame: the ground and the clutter (loaded and placed once).
    pub fn background(&self) -> &Scene {
        &self.background
    }

    /// Only the targets of `frame` (chessboards included), in the vehicle frame.
    pub fn targets_scene(&self, frame: usize) -> Result<Scene, SceneError> {
        let mut scene = Scene::default();
        self.push_targets(&mut scene, frame)?;
        Ok(scene)
    }

    fn push_targets(&self, scene: &mut Scene, frame: usize) -> Result<(), SceneError> {
        let dims = &self.loaded.scenario.targets;
        for t in self.targets(frame)? {
            let model = match t.kind {
                TargetKind::Triangle => models::triangle_target(&dims.triangle),
                TargetKind::VCorner => models::v_corner_target(&dims.v_corner),
                TargetKind::Chessboard => models::chessboard_target(&dims.chessboard),
            };
            scene.append(model, t.vehicle_from_target, t.id, Some(t.kind));
        }
        Ok(())
    }
}

/// A target standing on the ground at `position_m`, its local +x turned to `yaw_deg`.
fn placement_pose(t: &TargetPlacement, ground_height_m: f64) -> RigidTransform {
    RigidTransform::from_rpy(
        DVec3::new(t.position_m[0], t.position_m[1], ground_height_m),
        0.0,
        0.0,
        t.yaw_deg.to_radians(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_frames_have_their_targets_and_the_clutter() {
        let loaded = LoadedScenario::load("paper").unwrap();
        let b = SceneBuilder::new(&loaded).unwrap();
        assert_eq!(b.frame_count(), loaded.scenario.frames.len());
        // The last board frame: a V carrying the chessboard.
        let last = (0..b.frame_count())
            .rev()
            .find(|&f| {
                b.targets(f)
                    .unwrap()
                    .iter()
                    .any(|t| t.kind == TargetKind::Chessboard)
            })
            .unwrap();
        let targets = b.targets(last).unwrap();
        assert_eq!(targets.len(), 2);
        assert_eq!(targets[1].kind, TargetKind::Chessboard);
        assert!((targets[1].vehicle_from_target.translation.z - 1.025).abs() < 1e-12);
        let scene = b.frame(last).unwrap();
        let ids: std::collections::BTreeSet<u32> =
            scene.objects.iter().map(|o| o.target_id).collect();
        assert_eq!(ids.into_iter().collect::<Vec<_>>(), vec![0, 1, 2]);
        // ground + 4 clutter + V + board
        assert_eq!(scene.objects.len(), 1 + loaded.scenario.clutter.len() + 2);
        assert!(b.frame(b.frame_count()).is_err());
    }

    #[test]
    fn missing_clutter_file_names_the_field_and_the_path() {
        let mut loaded = LoadedScenario::load("paper").unwrap();
        loaded.scenario.clutter[0].model = "does/not/exist.glb".into();
        let err = SceneBuilder::new(&loaded).err().unwrap().to_string();
        assert!(
            err.contains("clutter[0].model") && err.contains("does/not/exist.glb"),
            "{err}"
        );
        loaded.scenario.clutter[0].model = "builtin:tree".into();
        let err = SceneBuilder::new(&loaded).err().unwrap().to_string();
        assert!(err.contains("tree") && err.contains("wall"), "{err}");
    }
}
