//! The procedural aerial renderer: the ToOT scenarios (`car-chaser`,
//! `person-finder`, each with a train and a test phase) and pretraining
//! scenes with many object kinds ([`objects`]).
//!
//! A scenario is built in three steps, each deterministic in the seed:
//! 1. [`world::World`]: the town, rasterised once into a mip-mapped terrain;
//! 2. [`plan::Plan`]: the timeline (target, crowd or traffic, drone, events),
//!    computed without rasterising anything;
//! 3. [`Scenario::render`]: one frame from the plan, independent of every
//!    other frame, so frames render in parallel in any order.
//!
//! The ground truth is exact: the target sprite labels the pixels it covers
//! and every occluder drawn above it takes its pixels back, so the box is the
//! visible extent; a target less than [`MIN_VISIBLE`] visible (hidden or off
//! the frame) is absent.

pub mod actors;
pub mod camera;
pub mod compose;
pub mod effects;
pub mod noise;
pub mod objects;
pub mod path;
pub mod plan;
pub mod preview;
pub mod recipe;
pub mod sprite;
pub mod texture;
pub mod world;

use crate::geometry::BBox;
use crate::sequence::{Metadata, SequenceError, SequenceWriter};
use camera::Camera;
use compose::{Canvas, Placement};
use effects::Exposure;
use image::RgbImage;
use plan::Plan;
use rayon::prelude::*;
use recipe::{Recipe, FRAME_TIME};
use std::path::Path;
use world::World;

/// The share of the target's projected area that must be visible for the
/// target to count as present.
pub const MIN_VISIBLE: f64 = 0.3;

/// The built-in scenarios.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ScenarioName {
    /// Follow one car through town traffic.
    CarChaser,
    /// Find one person in a park crowd.
    PersonFinder,
}

impl ScenarioName {
    /// Both scenarios.
    pub const ALL: [ScenarioName; 2] = [ScenarioName::CarChaser, ScenarioName::PersonFinder];

    /// The command-line name (`car-chaser`, `person-finder`).
    pub fn as_str(self) -> &'static str {
        match self {
            ScenarioName::CarChaser => "car-chaser",
            ScenarioName::PersonFinder => "person-finder",
        }
    }
}

/// A scenario's phase: the detector trains on `train` and is tested on `test`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Phase {
    /// The training video.
    Train,
    /// The (harder) test video.
    Test,
}

impl Phase {
    /// Both phases.
    pub const ALL: [Phase; 2] = [Phase::Train, Phase::Test];

    /// `train` or `test`.
    pub fn as_str(self) -> &'static str {
        match self {
            Phase::Train => "train",
            Phase::Test => "test",
        }
    }
}

/// The paper's sequence lengths: CarChaser 878 / 317, PersonFinder 422 / 156.
pub fn default_frames(name: ScenarioName, phase: Phase) -> usize {
    match (name, phase) {
        (ScenarioName::CarChaser, Phase::Train) => 878,
        (ScenarioName::CarChaser, Phase::Test) => 317,
        (ScenarioName::PersonFinder, Phase::Train) => 422,
        (ScenarioName::PersonFinder, Phase::Test) => 156,
    }
}

/// The seed used when none is given.
pub const DEFAULT_SEED: u64 = 1;

/// What to render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScenarioSpec {
    /// Which scenario.
    pub name: ScenarioName,
    /// Which phase.
    pub phase: Phase,
    /// Seed of everything random.
    pub seed: u64,
    /// Number of frames.
    pub frames: usize,
    /// Frame width in pixels (720 in the contract).
    pub width: u32,
    /// Frame height in pixels (720 in the contract).
    pub height: u32,
    /// Terrain resolution relative to the recipe's (1.0 for real renders;
    /// tests use less to stay fast). The timeline does not depend on it.
    pub detail: f64,
}

impl ScenarioSpec {
    /// The contract's rendering: 720x720 frames, full detail, the paper's length.
    pub fn new(name: ScenarioName, phase: Phase, seed: u64) -> Self {
        Self {
            name,
            phase,
            seed,
            frames: default_frames(name, phase),
            width: 720,
            height: 720,
            detail: 1.0,
        }
    }
}

/// One rendered frame.
pub struct RenderedFrame {
    /// The image (before JPEG compression).
    pub image: RgbImage,
    /// The target's visible box, `None` when it is absent.
    pub truth: Option<BBox>,
    /// Visible share of the target's projected area.
    pub visible: f64,
    /// The visible boxes of the target's look-alikes (same colour, other
    /// details), each at least [`MIN_VISIBLE`] visible: the detections a
    /// detector must learn not to make.
    pub lookalikes: Vec<BBox>,
}

/// Why a scenario could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// Writing the sequence folder failed.
    #[error(transparent)]
    Sequence(#[from] SequenceError),
    /// A preview image could not be written.
    #[error("{path}: {source}")]
    Image {
        /// The image file.
        path: std::path::PathBuf,
        /// The encoder's error.
        #[source]
        source: image::ImageError,
    },
    /// The request makes no sense (e.g. zero frames or size).
    #[error("invalid scenario request: {0}")]
    Invalid(String),
}

/// A scenario ready to render: its world and its plan.
pub struct Scenario {
    spec: ScenarioSpec,
    recipe: Recipe,
    world: World,
    plan: Plan,
}

impl Scenario {
    /// Generates the world and plans the timeline.
    pub fn new(spec: ScenarioSpec) -> Result<Self, ScenarioError> {
        let (recipe, mut world, plan) = plan_timeline(&spec)?;
        world.cast_shadows();
        Ok(Self {
            spec,
            recipe,
            world,
            plan,
        })
    }

    /// What it renders.
    pub fn spec(&self) -> &ScenarioSpec {
        &self.spec
    }

    /// The timeline.
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The world.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The `scenario.json` of its sequence folder.
    pub fn metadata(&self) -> Metadata {
        Metadata {
            name: self.spec.name.as_str().to_string(),
            seed: self.spec.seed,
            phase: self.spec.phase.as_str().to_string(),
            width: self.spec.width,
            height: self.spec.height,
            frames: self.spec.frames,
        }
    }

    /// Renders frame `index` (0-based, below `spec().frames`).
    pub fn render(&self, index: usize) -> RenderedFrame {
        let (w, h) = (self.spec.width, self.spec.height);
        let pose = &self.plan.cameras[index];
        let cam = Camera::new(pose, w, h);
        let mut canvas = Canvas::new(w, h);
        let world = &self.world;
        let style = &world.style;
        canvas.terrain(world, &cam, noise::noise_seed(&[self.spec.seed, 0x6a1]));
        let view = ground_view(&cam);
        let visible = |p: [f64; 2], r: f64| {
            p[0] > view[0] - r && p[0] < view[2] + r && p[1] > view[1] - r && p[1] < view[3] + r
        };
        let reach = style.shadow;
        for above in [false, true] {
            let props: Vec<_> = world
                .props
                .iter()
                .filter(|p| p.above == above && visible(p.position, 40.0))
                .collect();
            let actors: Vec<_> = if above {
                Vec::new()
            } else {
                self.plan.others.iter().chain([&self.plan.target]).collect()
            };
            let at = |p: [f64; 2], heading: f64| Placement { position: p, heading };
            for p in &props {
                if let Some(shadow) = p.shadow {
                    canvas.darken(&cam, &world.sprites[shadow], at(p.position, p.heading), 0.5);
                }
            }
            for a in &actors {
                let pose = a.poses[index];
                if visible(pose.position, 20.0) {
                    canvas.shadow(
                        &cam,
                        &world.sprites[a.sprite(index)],
                        at(pose.position, pose.heading),
                        style.sun,
                        reach,
                        0.5,
                    );
                }
            }
            for p in &props {
                canvas.draw(
                    &cam,
                    &world.sprites[p.sprite],
                    at(p.position, p.heading),
                    above.then_some(0),
                );
            }
            for (k, a) in actors.iter().enumerate() {
                let pose = a.poses[index];
                if visible(pose.position, 20.0) {
                    canvas.draw(
                        &cam,
                        &world.sprites[a.sprite(index)],
                        at(pose.position, pose.heading),
                        self.label_of(k),
                    );
                }
            }
        }
        // The target is label 1, look-alike k label k + 2.
        let extents = canvas.labelled_extents(1 + self.plan.lookalikes.len() as u16);
        let visible_share = |actor: &plan::Actor, count: usize| {
            let pose = actor.poses[index];
            let ppm = cam.pixels_per_metre(pose.position[0], pose.position[1]);
            let projected_area = world.sprites[actor.sprite(index)].area as f64 * ppm * ppm;
            (count as f64 / projected_area.max(1e-9)).min(1.0)
        };
        let (truth, visible) = match extents[0] {
            Some((b, count)) => {
                let share = visible_share(&self.plan.target, count);
                ((share >= MIN_VISIBLE).then_some(b), share)
            }
            None => (None, 0.0),
        };
        let lookalikes = self.plan.others[self.plan.lookalikes.clone()]
            .iter()
            .zip(&extents[1..])
            .filter_map(|(actor, extent)| {
                let (b, count) = (*extent)?;
                (visible_share(actor, count) >= MIN_VISIBLE).then_some(b)
            })
            .collect();
        let scale = w as f64 / plan::REFERENCE_WIDTH;
        let smear = self.plan.smear[index];
        effects::motion_blur(&mut canvas, [smear[0] * scale, smear[1] * scale]);
        let t = (index as f64 * FRAME_TIME) as f32;
        let exposure = Exposure {
            gain: self.plan.exposure[index],
            tint: self.recipe.tint,
            clouds: self.recipe.clouds,
            cloud_seed: noise::noise_seed(&[self.spec.seed, self.spec.phase as u64, 0xc10d]),
            cloud_drift: [3.0 * t, 1.5 * t],
            altitude: pose.altitude as f32,
            noise: self.recipe.noise,
            noise_seed: noise::noise_seed(&[self.spec.seed, self.spec.phase as u64, index as u64, 0x5e75]),
        };
        RenderedFrame {
            image: effects::develop(&canvas, &cam, &exposure),
            truth,
            visible,
            lookalikes,
        }
    }

    /// The mask label of actor `k` in drawing order (the others, then the
    /// target): 1 for the target, `j + 2` for the `j`-th look-alike, none for
    /// the rest.
    fn label_of(&self, k: usize) -> Option<u16> {
        let lookalikes = &self.plan.lookalikes;
        if k == self.plan.others.len() {
            Some(1)
        } else {
            lookalikes.contains(&k).then(|| (k - lookalikes.start) as u16 + 2)
        }
    }

    /// Renders every frame in parallel into the sequence folder `dir`
    /// (frames, ground truth, look-alikes, `scenario.json`), calling `on_frame` once per
    /// frame (from any thread, in any order). Returns the ground truth.
    pub fn write(
        &self,
        dir: &Path,
        on_frame: impl Fn(usize, &RenderedFrame) + Sync,
    ) -> Result<Vec<Option<BBox>>, ScenarioError> {
        let writer =
            SequenceWriter::create(dir, self.spec.frames)?.with_jpeg_quality(self.recipe.jpeg_quality);
        let (truth, lookalikes): (Vec<_>, Vec<_>) = (0..self.spec.frames)
            .into_par_iter()
            .map(|i| {
                let frame = self.render(i);
                writer.write_frame(i, &frame.image)?;
                on_frame(i, &frame);
                Ok((frame.truth, frame.lookalikes))
            })
            .collect::<Result<Vec<_>, SequenceError>>()?
            .into_iter()
            .unzip();
        writer.write_lookalikes(&lookalikes)?;
        writer.finish(&truth, Some(&self.metadata()))?;
        Ok(truth)
    }
}

/// The recipe, world and plan of `spec`, before the props' shadows are cast
/// (the timeline does not need them, and they are the costly part).
fn plan_timeline(spec: &ScenarioSpec) -> Result<(Recipe, World, Plan), ScenarioError> {
    if spec.frames == 0 || spec.width < 16 || spec.height < 16 || !(spec.detail > 0.0 && spec.detail <= 4.0) {
        return Err(ScenarioError::Invalid(format!(
            "{} frames of {}x{} at detail {} (need frames > 0, sides >= 16, detail in (0, 4])",
            spec.frames, spec.width, spec.height, spec.detail
        )));
    }
    let recipe = Recipe::of(spec.name, spec.phase);
    let mut style = recipe.world.clone();
    style.texels_per_metre *= spec.detail;
    let world_seed = noise::mix(&[spec.seed, spec.name as u64, spec.phase as u64, 0x3021d]);
    let mut world = World::generate(style, world_seed);
    let plan_seed = noise::mix(&[spec.seed, spec.phase as u64]);
    let plan = Plan::build(spec.name, &recipe, plan_seed, spec.seed, spec.frames, &mut world);
    Ok((recipe, world, plan))
}

/// The ground rectangle `x0, y0, x1, y1` the camera sees.
fn ground_view(cam: &Camera) -> [f64; 4] {
    let (w, h) = cam.size();
    let mut b = [f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY];
    for (u, v) in [(0.0, 0.0), (w as f64, 0.0), (0.0, h as f64), (w as f64, h as f64)] {
        if let Some((x, y)) = cam.unproject(u, v) {
            b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
        }
    }
    b
}

#[cfg(test)]
mod tests;
