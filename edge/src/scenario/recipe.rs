//! Everything that differs between the scenarios and their phases, in one
//! table: the town, the target's size range, traffic, crowd, events and
//! light. The test phases are the harder ones, as in the paper: more clutter
//! and distractors, a smaller target, more occlusion and camera trouble.

use super::world::WorldStyle;
use super::{Phase, ScenarioName};

/// The parameters of one scenario phase.
#[derive(Clone, Debug)]
pub struct Recipe {
    /// The town.
    pub world: WorldStyle,
    /// Range of the target's on-screen length at nadir, pixels (720 wide);
    /// the drone's altitude range follows from it.
    pub target_px: (f64, f64),
    /// Range of the target's cruising speed, m/s.
    pub speed: (f64, f64),
    /// Ordinary vehicles or people around the target.
    pub others: usize,
    /// Look-alikes of the target (same colour, other details).
    pub lookalikes: usize,
    /// Vehicles driving through a person-finder scene.
    pub traffic: usize,
    /// Mean frames between gusts (sudden camera jerks).
    pub gust_every: f64,
    /// Times the operator pans away and loses the target.
    pub look_aways: usize,
    /// Occluders (bridges for cars, awnings for people) put on the route.
    pub route_occluders: usize,
    /// Extra trees overhanging the route.
    pub route_trees: usize,
    /// Largest share of the frames the route's occluders and trees may hide
    /// the target in (occluders past it are dropped).
    pub max_hidden: f64,
    /// Largest camera tilt from nadir, radians.
    pub max_tilt: f64,
    /// Overall exposure gain.
    pub exposure: f32,
    /// Colour of the light (multiplies every pixel).
    pub tint: [f32; 3],
    /// Darkness of cloud shadows (0: no clouds).
    pub clouds: f32,
    /// Sensor noise, standard deviation in 8-bit levels.
    pub noise: f32,
    /// JPEG quality of the frames.
    pub jpeg_quality: u8,
}

/// Frames between two consecutive frames, seconds.
pub const FRAME_TIME: f64 = 1.0 / 12.0;

impl Recipe {
    /// The recipe of `name` in `phase`.
    pub fn of(name: ScenarioName, phase: Phase) -> Self {
        let test = phase == Phase::Test;
        let noon = [0.55f32, -0.83];
        let evening = [-0.8f32, -0.6];
        let town = WorldStyle {
            size: 480.0,
            texels_per_metre: 5.5,
            block: (55.0, 110.0),
            road_width: 8.0,
            sidewalk: 2.0,
            markings: true,
            land_use: [3.0, 2.0, 3.0, 1.5, 1.0, 1.0, 0.3, 0.3],
            street_trees: if test { 0.55 } else { 0.3 },
            parked: if test { 0.75 } else { 0.5 },
            sun: if test { evening } else { noon },
            shadow: if test { 1.6 } else { 0.6 },
            grass: if test { [0.4, 0.42, 0.2] } else { [0.3, 0.43, 0.17] },
        };
        match name {
            ScenarioName::CarChaser => Self {
                world: town,
                target_px: if test { (9.0, 110.0) } else { (11.0, 170.0) },
                speed: (6.0, 12.0),
                others: if test { 26 } else { 14 },
                lookalikes: if test { 7 } else { 3 },
                traffic: 0,
                gust_every: if test { 60.0 } else { 110.0 },
                look_aways: 2,
                route_occluders: if test { 3 } else { 2 },
                route_trees: if test { 12 } else { 5 },
                max_hidden: if test { 0.2 } else { 0.12 },
                max_tilt: 0.35,
                exposure: if test { 0.9 } else { 1.0 },
                tint: if test { [1.08, 0.96, 0.82] } else { [1.0, 1.0, 1.0] },
                clouds: if test { 0.25 } else { 0.35 },
                noise: if test { 3.5 } else { 2.5 },
                jpeg_quality: if test { 80 } else { 88 },
            },
            ScenarioName::PersonFinder => Self {
                world: WorldStyle {
                    size: 300.0,
                    texels_per_metre: 12.0,
                    block: (45.0, 75.0),
                    road_width: 6.0,
                    sidewalk: 2.5,
                    land_use: [0.3, 4.0, 1.5, 1.0, 0.7, 0.7, 2.0, 0.2],
                    street_trees: if test { 0.6 } else { 0.35 },
                    ..town
                },
                target_px: if test { (6.0, 50.0) } else { (10.0, 130.0) },
                speed: (1.2, 1.7),
                others: if test { 70 } else { 30 },
                lookalikes: if test { 12 } else { 4 },
                traffic: if test { 10 } else { 5 },
                gust_every: if test { 55.0 } else { 100.0 },
                look_aways: if test { 2 } else { 1 },
                route_occluders: if test { 4 } else { 2 },
                route_trees: if test { 8 } else { 3 },
                max_hidden: if test { 0.2 } else { 0.12 },
                max_tilt: 0.3,
                exposure: if test { 0.9 } else { 1.0 },
                tint: if test { [1.08, 0.96, 0.82] } else { [1.0, 1.0, 1.0] },
                clouds: if test { 0.25 } else { 0.35 },
                noise: if test { 3.5 } else { 2.5 },
                jpeg_quality: if test { 80 } else { 88 },
            },
        }
    }

    /// The target's length, metres (a car's, or a walking person's stride
    /// extent), which maps `target_px` to altitudes.
    pub fn target_length(name: ScenarioName) -> f64 {
        match name {
            ScenarioName::CarChaser => 4.6,
            ScenarioName::PersonFinder => 0.75,
        }
    }
}
