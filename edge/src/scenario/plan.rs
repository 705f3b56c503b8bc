//! The timeline of a scenario, computed before any pixel: where the target
//! and every other actor is in each frame, where the drone is and how its
//! camera points, and the hard events (gusts, fast turns, the operator
//! looking away). Cheap enough to plan a full phase in a test.

use super::actors::{awning_sprite, bridge_sprite, canopy_sprite, CarLook, PersonLook};
use super::camera::{Camera, CameraPose, FIELD_OF_VIEW_DEG};
use super::noise::{noise_seed, rng, value};
use super::path::Path;
use super::recipe::{Recipe, FRAME_TIME};
use super::sprite::Sprite;
use super::world::{LandUse, Prop, World};
use super::ScenarioName;
use crate::geometry::BBox;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::{FRAC_PI_2, TAU};
use std::ops::Range;

/// The image width the recipes' pixel sizes refer to.
pub const REFERENCE_WIDTH: f64 = 720.0;

// How cars drive (speeds in m/s, distances in metres): a cruising speed
// held for a few seconds, slower through corners, an occasional stop, and
// bounded acceleration so that the tracker sees plausible motion.

/// Frames a car (or a walker) keeps a chosen speed before choosing again.
const CAR_SPEED_HOLD: Range<usize> = 30..100;
/// Chance per frame that a moving car stops (traffic, parking).
const CAR_STOP_CHANCE: f64 = 0.004;
/// Length of a stop, frames.
const CAR_STOP_FRAMES: Range<usize> = 20..50;
/// How far ahead a car looks for a corner: this, plus a second of travel.
const CORNER_LOOKAHEAD: f64 = 10.0;
/// A turn ahead sharper than this (radians) slows a car to [`CORNER_SPEED`].
const SHARP_TURN: f64 = 0.6;
/// A car's speed through a sharp corner.
const CORNER_SPEED: f64 = 4.5;
/// A car's braking and acceleration, m/s².
const CAR_BRAKING: f64 = 4.0;
const CAR_ACCELERATION: f64 = 2.5;
/// Route length beyond what the fastest car covers in the phase, so that no
/// car reaches the end of its route.
const ROUTE_SLACK: f64 = 200.0;
/// How far ahead of or behind the target a convoy look-alike drives.
const CONVOY_GAP: Range<f64> = 12.0..40.0;

// How people walk: strolls with pauses and, for the target, bursts of
// jogging, along legs that avoid houses, forest and water.

/// Frames a walker keeps a chosen pace.
const WALK_PACE_HOLD: Range<usize> = 25..90;
/// The target's jogging speed.
const JOG_SPEED: f64 = 3.2;
/// A walker's change of speed, m/s².
const WALK_ACCELERATION: f64 = 2.0;
/// Metres per gait cycle (two steps).
const STRIDE: f64 = 1.3;
/// Length of one straight leg of a walk.
const WALK_LEG: Range<f64> = 8.0..25.0;

/// How the drone's camera moves: it follows the target with a lag, and
/// gusts, fast turns and the operator looking away disturb it.
struct CameraMotion {
    /// Share of the hard events that are gusts (the rest are fast turns).
    gust_share: f64,
    /// Frames a gust lasts.
    gust_frames: usize,
    /// Frames a fast turn lasts.
    turn_frames: usize,
    /// Frames a look-away lasts (at most a quarter of its stretch).
    look_away_frames: Range<usize>,
    /// Frames the camera takes to swing back after a look-away, during
    /// which the target's size extremes are not placed.
    lag_frames: usize,
    /// Share of the distance to where it should look that the camera
    /// closes each frame.
    pursuit_gain: f64,
    /// Share of a gust's push left after each frame.
    gust_decay: f64,
    /// Share of the yaw rate kept each frame.
    yaw_damping: f64,
    /// The yaw rate's limit, radians a frame.
    max_yaw_rate: f64,
}

/// The drone's camera in every scenario.
const CAMERA: CameraMotion = CameraMotion {
    gust_share: 0.7,
    gust_frames: 6,
    turn_frames: 18,
    look_away_frames: 50..90,
    lag_frames: 20,
    pursuit_gain: 0.14,
    gust_decay: 0.55,
    yaw_damping: 0.93,
    max_yaw_rate: 0.07,
};

/// Where an actor is in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Centre on the ground, metres.
    pub position: [f64; 2],
    /// Direction it faces, radians from east towards south.
    pub heading: f64,
    /// Walking phase in `[0, 1)` (0 for vehicles).
    pub gait: f64,
}

/// Something that moves: its sprites (one, or a walking cycle) and its poses.
#[derive(Clone, Debug)]
pub struct Actor {
    /// Indices into [`World::sprites`]; a pose's gait picks one.
    pub sprites: Vec<usize>,
    /// One pose per frame.
    pub poses: Vec<Pose>,
}

impl Actor {
    /// The sprite for frame `frame`.
    pub fn sprite(&self, frame: usize) -> usize {
        let g = self.poses[frame].gait;
        self.sprites[((g * self.sprites.len() as f64) as usize).min(self.sprites.len() - 1)]
    }
}

/// Kinds of hard camera events.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EventKind {
    /// A gust jerks the drone sideways for a few frames.
    Gust,
    /// The drone yaws fast.
    Turn,
    /// The operator pans away from the target and back.
    LookAway,
}

/// A hard event on the timeline.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Event {
    /// What happens.
    pub kind: EventKind,
    /// First frame (0-based).
    pub frame: usize,
    /// Duration in frames.
    pub frames: usize,
}

/// The whole timeline of one scenario phase.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The target instance.
    pub target: Actor,
    /// Everyone else, in drawing order.
    pub others: Vec<Actor>,
    /// Which of `others` are the target's look-alikes.
    pub lookalikes: Range<usize>,
    /// The camera in each frame.
    pub cameras: Vec<CameraPose>,
    /// Image motion of the scene during each frame's exposure, pixels at the
    /// reference width (what motion blur smears along).
    pub smear: Vec<[f64; 2]>,
    /// Exposure gain of each frame (slow auto-exposure drift).
    pub exposure: Vec<f32>,
    /// The hard events, in time order.
    pub events: Vec<Event>,
}

/// The focal length of the reference camera, pixels.
pub fn reference_focal() -> f64 {
    REFERENCE_WIDTH / (2.0 * (FIELD_OF_VIEW_DEG.to_radians() / 2.0).tan())
}

impl Plan {
    /// Plans `frames` frames of `name` with `recipe` in `world` (adding the
    /// actors' sprites and the route's occluders to it). `seed` drives the
    /// timeline; `target_seed` only the target's look, so that a scenario's
    /// phases (different timelines) share their target instance.
    pub fn build(
        name: ScenarioName,
        recipe: &Recipe,
        seed: u64,
        target_seed: u64,
        frames: usize,
        world: &mut World,
    ) -> Self {
        let frames = frames.max(1);
        let mut r = rng(&[seed, name as u64, 0x91a7]);
        let mut look_rng = rng(&[target_seed, name as u64, 0x7a6e]);
        let (target, others, lookalikes) = match name {
            ScenarioName::CarChaser => {
                let look = CarLook::target(&mut look_rng);
                let (target, others) = plan_traffic(recipe, frames, world, &mut r, Some(look));
                (target, others, 0..recipe.lookalikes)
            }
            ScenarioName::PersonFinder => {
                let look = PersonLook::target(&mut look_rng);
                let (target, mut others) = plan_crowd(recipe, frames, world, &mut r, look);
                let (_, cars) = plan_traffic(
                    &Recipe {
                        others: recipe.traffic,
                        lookalikes: 0,
                        ..recipe.clone()
                    },
                    frames,
                    world,
                    &mut r,
                    None,
                );
                let lookalikes = cars.len()..cars.len() + recipe.lookalikes;
                others.splice(0..0, cars);
                (target, others, lookalikes)
            }
        };
        place_route_occluders(name, recipe, &target, world, &mut r);
        let (cameras, events) = plan_camera(name, recipe, &target, frames, &mut r);
        let smear = (0..frames)
            .map(|t| {
                let prev = &cameras[t.saturating_sub(1)];
                let cam = Camera::new(&cameras[t], REFERENCE_WIDTH as u32, REFERENCE_WIDTH as u32);
                let (u, v) = cam
                    .project(prev.look_at[0], prev.look_at[1])
                    .unwrap_or((360.0, 360.0));
                // A quarter of the frame interval is exposed.
                [
                    0.25 * (REFERENCE_WIDTH / 2.0 - u),
                    0.25 * (REFERENCE_WIDTH / 2.0 - v),
                ]
            })
            .collect();
        let drift = noise_seed(&[seed, 0xe4]);
        let exposure = (0..frames)
            .map(|t| recipe.exposure * (0.94 + 0.12 * value(drift, t as f32 / 70.0, 0.5)))
            .collect();
        Self {
            target,
            others,
            lookalikes,
            cameras,
            smear,
            exposure,
            events,
        }
    }

    /// The target's box as projected, before occlusion and clipping (the
    /// box of its sprite's corners) in a `width x height` frame.
    pub fn projected_target(&self, world: &World, frame: usize, width: u32, height: u32) -> Option<BBox> {
        let cam = Camera::new(&self.cameras[frame], width, height);
        let pose = &self.target.poses[frame];
        let sprite = &world.sprites[self.target.sprite(frame)];
        projected_corners(&cam, pose, [sprite.extent[0] as f64, sprite.extent[1] as f64])
    }
}

/// The screen box of a `size` (metres along/across) rectangle at `pose`.
pub fn projected_corners(cam: &Camera, pose: &Pose, size: [f64; 2]) -> Option<BBox> {
    let (s, c) = pose.heading.sin_cos();
    let mut b: Option<[f64; 4]> = None;
    for (du, dv) in [(-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)] {
        let (u, v) = (du * size[0], dv * size[1]);
        let (x, y) = (pose.position[0] + u * c - v * s, pose.position[1] + u * s + v * c);
        let (px, py) = cam.project(x, y)?;
        b = Some(match b {
            None => [px, py, px, py],
            Some([x0, y0, x1, y1]) => [x0.min(px), y0.min(py), x1.max(px), y1.max(py)],
        });
    }
    b.map(|[x0, y0, x1, y1]| BBox::from_corners(x0, y0, x1, y1))
}

/// Cars on the road grid: the target (when given) and `others`, some of
/// them look-alikes, some driving the target's route ahead or behind it.
fn plan_traffic(
    recipe: &Recipe,
    frames: usize,
    world: &mut World,
    r: &mut ChaCha8Rng,
    target: Option<CarLook>,
) -> (Actor, Vec<Actor>) {
    let size = world.style.size;
    let need = recipe.speed.1 * frames as f64 * FRAME_TIME + ROUTE_SLACK;
    let target_path = grid_route(world, r, size * 0.3, need);
    let look = target.clone().unwrap_or_else(|| CarLook::random(r));
    let target_sprite = world.add_sprite(look.sprite());
    let target_actor = Actor {
        sprites: vec![target_sprite],
        poses: drive(&target_path, recipe.speed, frames, r, 0.0),
    };
    let travelled = travelled(&target_actor.poses);
    let mut others = Vec::new();
    for k in 0..recipe.others {
        let look = match &target {
            Some(t) if k < recipe.lookalikes => CarLook::distractor_of(t, r),
            _ => CarLook::random(r),
        };
        let sprite = world.add_sprite(look.sprite());
        // Every third look-alike drives in convoy with the target.
        let poses = if target.is_some() && k % 3 == 0 && k < recipe.lookalikes {
            let lead = r.random_range(CONVOY_GAP) * if r.random_bool(0.5) { 1.0 } else { -1.0 };
            target_actor
                .poses
                .iter()
                .enumerate()
                .map(|(t, p)| {
                    let s = travelled[t] + lead;
                    Pose {
                        position: target_path.at(s),
                        heading: target_path.heading(s),
                        gait: p.gait,
                    }
                })
                .collect()
        } else {
            let path = grid_route(world, r, size * 0.12, need);
            let start = r.random_range(0.0..60.0);
            drive(&path, recipe.speed, frames, r, start)
        };
        others.push(Actor {
            sprites: vec![sprite],
            poses,
        });
    }
    (target_actor, others)
}

/// The distance covered by `poses` up to each frame (a drive along a
/// path is monotone, so this is the arc length reached).
fn travelled(poses: &[Pose]) -> Vec<f64> {
    let mut total = 0.0;
    let mut out = Vec::with_capacity(poses.len());
    for (t, p) in poses.iter().enumerate() {
        if t > 0 {
            let q = poses[t - 1].position;
            total += (p.position[0] - q[0]).hypot(p.position[1] - q[1]);
        }
        out.push(total);
    }
    out
}

/// A route along the road grid through intersections at least `margin`
/// metres from the world's edges, driving on the right, `need` metres long.
fn grid_route(world: &World, r: &mut ChaCha8Rng, margin: f64, need: f64) -> Path {
    let size = world.style.size;
    let inside = |lines: &[f64]| -> Vec<usize> {
        let v: Vec<usize> = (0..lines.len())
            .filter(|&i| lines[i] > margin && lines[i] < size - margin)
            .collect();
        if v.len() >= 2 {
            v
        } else {
            (0..lines.len()).collect()
        }
    };
    let (xs, ys) = (inside(&world.roads_x), inside(&world.roads_y));
    let mut node = (xs[r.random_range(0..xs.len())], ys[r.random_range(0..ys.len())]);
    let dirs = [(1i64, 0i64), (0, 1), (-1, 0), (0, -1)];
    let mut dir = dirs[r.random_range(0..4)];
    let valid = |n: (usize, usize), d: (i64, i64)| {
        let (i, j) = (n.0 as i64 + d.0, n.1 as i64 + d.1);
        i >= 0 && j >= 0 && xs.contains(&(i as usize)) && ys.contains(&(j as usize))
    };
    let at = |n: (usize, usize)| [world.roads_x[n.0], world.roads_y[n.1]];
    let mut nodes = vec![node];
    let mut length = 0.0;
    while length < need && nodes.len() < 400 {
        let (left, right) = ((dir.1, -dir.0), (-dir.1, dir.0));
        let choice = match r.random_range(0..4) {
            0 => left,
            1 => right,
            _ => dir,
        };
        let next_dir = [choice, dir, left, right, (-dir.0, -dir.1)]
            .into_iter()
            .find(|&d| valid(node, d))
            .unwrap_or(dir);
        if !valid(node, next_dir) {
            break;
        }
        dir = next_dir;
        let next = ((node.0 as i64 + dir.0) as usize, (node.1 as i64 + dir.1) as usize);
        let (a, b) = (at(node), at(next));
        length += (b[0] - a[0]).abs() + (b[1] - a[1]).abs();
        node = next;
        nodes.push(node);
    }
    // Keep to the right lane: offset each point along the mitred normal.
    let lane = world.style.road_width / 4.0;
    let centre: Vec<[f64; 2]> = nodes.iter().map(|&n| at(n)).collect();
    let normal = |a: [f64; 2], b: [f64; 2]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let l = (dx * dx + dy * dy).sqrt().max(1e-9);
        [-dy / l, dx / l]
    };
    let n = centre.len();
    if n < 2 {
        let c = centre[0];
        return Path::rounded(&[c, [c[0] + 1.0, c[1]]], 1.0);
    }
    let points: Vec<[f64; 2]> = (0..n)
        .map(|k| {
            let n1 = normal(
                centre[k.saturating_sub(1).min(n - 2)],
                centre[k.max(1).min(n - 1)],
            );
            let n2 = normal(centre[k.min(n - 2)], centre[(k + 1).min(n - 1)]);
            let dot = 1.0 + n1[0] * n2[0] + n1[1] * n2[1];
            let m = if dot > 0.2 {
                [(n1[0] + n2[0]) / dot, (n1[1] + n2[1]) / dot]
            } else {
                n1
            };
            [centre[k][0] + lane * m[0], centre[k][1] + lane * m[1]]
        })
        .collect();
    Path::rounded(&points, 7.0)
}

/// Drives `path` for `frames` frames: cruising speeds in `speed` that
/// change every few seconds, slowing for corners, sometimes stopping.
fn drive(path: &Path, speed: (f64, f64), frames: usize, r: &mut ChaCha8Rng, start: f64) -> Vec<Pose> {
    let (mut s, mut v) = (start, r.random_range(speed.0..speed.1));
    let (mut cruise, mut hold) = (v, 0usize);
    let mut stop = 0usize;
    (0..frames)
        .map(|_| {
            if hold == 0 {
                cruise = r.random_range(speed.0..speed.1);
                hold = r.random_range(CAR_SPEED_HOLD);
            }
            hold -= 1;
            if stop == 0 && r.random_bool(CAR_STOP_CHANCE) {
                stop = r.random_range(CAR_STOP_FRAMES);
            }
            let corner = path.turn_ahead(s, CORNER_LOOKAHEAD + v);
            let mut want = if corner > SHARP_TURN {
                cruise.min(CORNER_SPEED)
            } else {
                cruise
            };
            if stop > 0 {
                stop -= 1;
                want = 0.0;
            }
            let dv = (want - v).clamp(-CAR_BRAKING * FRAME_TIME, CAR_ACCELERATION * FRAME_TIME);
            v += dv;
            let pose = Pose {
                position: path.at(s),
                heading: path.heading(s),
                gait: 0.0,
            };
            s += v * FRAME_TIME;
            pose
        })
        .collect()
}

/// People walking across parks and squares: the target and the crowd.
fn plan_crowd(
    recipe: &Recipe,
    frames: usize,
    world: &mut World,
    r: &mut ChaCha8Rng,
    target: PersonLook,
) -> (Actor, Vec<Actor>) {
    const GAIT_FRAMES: usize = 8;
    let cycle = |world: &mut World, look: &PersonLook| -> Vec<usize> {
        (0..GAIT_FRAMES)
            .map(|g| world.add_sprite(look.sprite(g as f32 / GAIT_FRAMES as f32, 0.22)))
            .collect()
    };
    let size = world.style.size;
    let need = 3.0 * frames as f64 * FRAME_TIME + 30.0;
    let start = walkable_point(world, r, [size * 0.5, size * 0.5], size * 0.15);
    let path = walk_route(world, r, start, size * 0.2, need);
    let target_actor = Actor {
        sprites: cycle(world, &target),
        poses: walk(&path, recipe.speed, frames, r, true),
    };
    let mut others = Vec::new();
    for k in 0..recipe.others {
        let look = if k < recipe.lookalikes {
            PersonLook::distractor_of(&target, r)
        } else {
            PersonLook::random(r)
        };
        // The crowd gathers where the target walks.
        let anchor = target_actor.poses[r.random_range(0..frames)].position;
        let begin = walkable_point(world, r, anchor, 40.0);
        let poses = if r.random_bool(0.3) {
            let heading = r.random_range(0.0..TAU);
            vec![
                Pose {
                    position: begin,
                    heading,
                    gait: 0.0
                };
                frames
            ]
        } else {
            let path = walk_route(world, r, begin, size * 0.1, need);
            walk(&path, recipe.speed, frames, r, false)
        };
        others.push(Actor {
            sprites: cycle(world, &look),
            poses,
        });
    }
    (target_actor, others)
}

fn walkable(world: &World, p: [f64; 2], margin: f64) -> bool {
    let size = world.style.size;
    p.iter().all(|&c| c > margin && c < size - margin)
        && !matches!(
            world.land_use(p[0], p[1]),
            Some(LandUse::Residential | LandUse::Forest | LandUse::Water)
        )
}

fn walkable_point(world: &World, r: &mut ChaCha8Rng, around: [f64; 2], radius: f64) -> [f64; 2] {
    for _ in 0..100 {
        let p = [
            around[0] + r.random_range(-radius..radius),
            around[1] + r.random_range(-radius..radius),
        ];
        if walkable(world, p, 5.0) {
            return p;
        }
    }
    around
}

/// A walk of straight legs between waypoints that avoids houses, forest and water.
fn walk_route(world: &World, r: &mut ChaCha8Rng, start: [f64; 2], margin: f64, need: f64) -> Path {
    let mut points = vec![start];
    let mut heading = r.random_range(0.0..TAU);
    let (mut length, mut dead_ends) = (0.0, 0);
    while length < need && points.len() < 500 && dead_ends < 20 {
        let here = *points.last().unwrap();
        let leg = (0..30).find_map(|attempt| {
            let turn = r.random_range(-1.0..1.0) * (0.6 + attempt as f64 * 0.1);
            let h = heading + turn;
            let d = r.random_range(WALK_LEG);
            let end = [here[0] + d * h.cos(), here[1] + d * h.sin()];
            let clear = (1..=(d / 2.0) as usize).all(|k| {
                let t = k as f64 * 2.0 / d;
                walkable(
                    world,
                    [here[0] + (end[0] - here[0]) * t, here[1] + (end[1] - here[1]) * t],
                    margin,
                )
            });
            clear.then_some((end, h, d))
        });
        match leg {
            Some((end, h, d)) => {
                points.push(end);
                heading = h;
                length += d;
            }
            None => {
                heading += std::f64::consts::PI;
                dead_ends += 1;
            }
        }
    }
    if points.len() < 2 {
        points.push([start[0] + 1.0, start[1]]);
    }
    Path::rounded(&points, 3.0)
}

/// Walks `path`: strolling speeds in `speed`, pauses, and (for the target)
/// bursts of jogging.
fn walk(path: &Path, speed: (f64, f64), frames: usize, r: &mut ChaCha8Rng, jogs: bool) -> Vec<Pose> {
    let (mut s, mut v, mut gait) = (0.0, r.random_range(speed.0..speed.1), r.random_range(0.0..1.0));
    let (mut want, mut hold) = (v, 0usize);
    (0..frames)
        .map(|_| {
            if hold == 0 {
                hold = r.random_range(WALK_PACE_HOLD);
                want = match r.random_range(0..10) {
                    0 => 0.0,
                    1 | 2 if jogs => JOG_SPEED,
                    _ => r.random_range(speed.0..speed.1),
                };
            }
            hold -= 1;
            v += (want - v).clamp(-WALK_ACCELERATION * FRAME_TIME, WALK_ACCELERATION * FRAME_TIME);
            let pose = Pose {
                position: path.at(s),
                heading: path.heading(s),
                gait,
            };
            s += v * FRAME_TIME;
            gait = (gait + v * FRAME_TIME / STRIDE).fract();
            pose
        })
        .collect()
}

/// Whether an overhead `sprite` centred at `position`, its `+u` turned to
/// `heading`, hides what passes beneath at `point`: inside the ellipse of
/// 0.45 of its extent along each of its axes (most of its half-sides). For
/// a round canopy that is a circle; an awning or a bridge hides along its
/// long side too, which a circle of its shorter half-side would miss.
pub fn covers(sprite: &Sprite, position: [f64; 2], heading: f64, point: [f64; 2]) -> bool {
    let (s, c) = heading.sin_cos();
    let (dx, dy) = (point[0] - position[0], point[1] - position[1]);
    let (u, v) = (c * dx + s * dy, -s * dx + c * dy);
    let (a, b) = (
        0.45 * f64::from(sprite.extent[0]),
        0.45 * f64::from(sprite.extent[1]),
    );
    (u / a).powi(2) + (v / b).powi(2) < 1.0
}

/// Bridges (cars) or awnings (people) across the target's route, plus trees
/// overhanging it, so that the target is hidden now and then.
///
/// Each occluder stands on the target's route, so how much of the timeline
/// it hides depends on how far the target travels, not on the occluder count:
/// a short phase (a 13-second walk of 20 m) is covered end to end by a dozen
/// of them. So occluders are budgeted by the frames they hide (where one
/// [`covers`] the target), street trees already over the route
/// included: one that would take the hidden frames past `recipe.max_hidden`
/// of the timeline is dropped.
fn place_route_occluders(
    name: ScenarioName,
    recipe: &Recipe,
    target: &Actor,
    world: &mut World,
    r: &mut ChaCha8Rng,
) {
    let n = target.poses.len();
    if n < 2 {
        return;
    }
    let budget = (recipe.max_hidden * n as f64).floor() as usize;
    let mut hidden = vec![false; n];
    let mut used = 0;
    // Marks the frames `sprite` at `at`, turned to `heading`, newly hides,
    // unless that takes the hidden frames past `limit`.
    let mut claim = |sprite: &Sprite, at: [f64; 2], heading: f64, limit: usize| {
        let new: Vec<usize> = (0..n)
            .filter(|&t| !hidden[t] && covers(sprite, at, heading, target.poses[t].position))
            .collect();
        if used + new.len() > limit {
            return false;
        }
        used += new.len();
        for t in new {
            hidden[t] = true;
        }
        true
    };
    // Street trees over the route get half the budget at most (the others
    // are felled), the route's own occluders the rest.
    let sprites = &world.sprites;
    world
        .props
        .retain(|q| !q.above || claim(&sprites[q.sprite], q.position, q.heading, budget / 2));
    let mut place = |world: &mut World, sprite: Sprite, position: [f64; 2], heading: f64| {
        if claim(&sprite, position, heading, budget) {
            let sprite = world.add_sprite(sprite);
            world.props.push(Prop {
                sprite,
                position,
                heading,
                above: true,
                shadow: None,
            });
        }
    };
    for k in 0..recipe.route_occluders {
        let t = (n * (2 * k + 1) / (2 * recipe.route_occluders)).min(n - 1);
        let pose = target.poses[t];
        let (sprite, heading) = match name {
            ScenarioName::CarChaser => {
                // A bridge across the road, square to it.
                let road = (pose.heading / FRAC_PI_2).round() * FRAC_PI_2;
                (bridge_sprite(r.random_range(8.0..13.0), 40.0), road)
            }
            ScenarioName::PersonFinder => {
                let size = [r.random_range(3.0..6.0), r.random_range(3.0..5.0)];
                (awning_sprite(r, size), pose.heading + r.random_range(-0.3..0.3))
            }
        };
        place(world, sprite, pose.position, heading);
    }
    let (sun, green) = (world.style.sun, [0.16, 0.26, 0.1]);
    for k in 0..recipe.route_trees {
        // The same draws whether or not the tree is kept, so that the camera's
        // stream (drawn after this) does not depend on the budget.
        let t = r.random_range(0..n);
        let pose = target.poses[t];
        let radius = r.random_range(2.5..5.0)
            * if name == ScenarioName::PersonFinder {
                0.8
            } else {
                1.0
            };
        let side = radius * r.random_range(0.3..0.9) * if r.random_bool(0.5) { 1.0 } else { -1.0 };
        let (s, c) = pose.heading.sin_cos();
        let position = [pose.position[0] - s * side, pose.position[1] + c * side];
        let canopy = canopy_sprite(noise_seed(&[k as u64, 0x77ee]), radius as f32, sun, green);
        place(world, canopy, position, 0.0);
    }
}

/// The drone: it follows the target with lag, climbs and descends over the
/// recipe's altitude range, yaws slowly, tilts, and suffers the events.
fn plan_camera(
    name: ScenarioName,
    recipe: &Recipe,
    target: &Actor,
    frames: usize,
    r: &mut ChaCha8Rng,
) -> (Vec<CameraPose>, Vec<Event>) {
    let focal = reference_focal();
    let length = Recipe::target_length(name);
    let (h_lo, h_hi) = (
        focal * length / recipe.target_px.1,
        focal * length / recipe.target_px.0,
    );
    let mut events = Vec::new();
    let gusts = (frames as f64 / recipe.gust_every).round() as usize;
    for _ in 0..gusts {
        let kind = if r.random_bool(CAMERA.gust_share) {
            EventKind::Gust
        } else {
            EventKind::Turn
        };
        events.push(Event {
            kind,
            frame: r.random_range(0..frames),
            frames: if kind == EventKind::Gust {
                CAMERA.gust_frames
            } else {
                CAMERA.turn_frames
            },
        });
    }
    // Look-aways in separate stretches of the timeline, none in the first 10 frames.
    let span = frames / recipe.look_aways.max(1);
    if span >= 60 {
        for k in 0..recipe.look_aways {
            // At most a quarter of its stretch, so that short phases keep the target.
            let length = r.random_range(CAMERA.look_away_frames).min(span / 4);
            let frame = k * span + r.random_range(10..span - length);
            events.push(Event {
                kind: EventKind::LookAway,
                frame,
                frames: length,
            });
        }
    }
    events.sort_by_key(|e| e.frame);
    // The size extremes must be seen: not while the operator looks away
    // (nor while the camera is still swinging back).
    let watched = |t: usize| {
        !events.iter().any(|e| {
            e.kind == EventKind::LookAway && t + 5 >= e.frame && t < e.frame + e.frames + CAMERA.lag_frames
        })
    };
    let altitude = altitude_schedule(frames, h_lo, h_hi, watched, r);
    let mut look = target.poses[0].position;
    let (mut yaw, mut yaw_rate) = (r.random_range(0.0..TAU), 0.0f64);
    let mut shake = [0.0f64; 2];
    let jitter = noise_seed(&[r.random(), 0x1177]);
    let mut cameras = Vec::with_capacity(frames);
    let away_dir = r.random_range(0.0..TAU);
    for (t, &h) in altitude.iter().enumerate().take(frames) {
        let metres_per_px = h / focal;
        let pose = target.poses[t];
        let prev = target.poses[t.saturating_sub(1)].position;
        let vel = [
            (pose.position[0] - prev[0]) / FRAME_TIME,
            (pose.position[1] - prev[1]) / FRAME_TIME,
        ];
        let mut want = [pose.position[0] + 0.5 * vel[0], pose.position[1] + 0.5 * vel[1]];
        for e in events.iter().filter(|e| t >= e.frame && t < e.frame + e.frames) {
            let local = (t - e.frame) as f64;
            match e.kind {
                EventKind::Gust if t == e.frame => {
                    let a = r.random_range(0.0..TAU);
                    let px = r.random_range(50.0..140.0) * 0.45;
                    shake = [px * metres_per_px * a.cos(), px * metres_per_px * a.sin()];
                    yaw_rate += r.random_range(-0.06..0.06);
                }
                EventKind::Turn if t == e.frame => {
                    yaw_rate += r.random_range(0.035..0.06) * if r.random_bool(0.5) { 1.0 } else { -1.0 }
                }
                EventKind::LookAway => {
                    // Ramp out, hold, ramp back, each ramp a quarter of the event at most.
                    let edge = (e.frames as f64 / 4.0).min(25.0);
                    let ramp = (local / edge)
                        .min((e.frames as f64 - local) / edge)
                        .clamp(0.0, 1.0);
                    let ramp = ramp * ramp * (3.0 - 2.0 * ramp);
                    let d = 1.1 * REFERENCE_WIDTH * metres_per_px * ramp;
                    let a = away_dir + e.frame as f64;
                    want = [want[0] + d * a.cos(), want[1] + d * a.sin()];
                }
                _ => {}
            }
        }
        // Lagging pursuit, plus the gust's decaying push and a little hovering wobble.
        look = [
            look[0] + CAMERA.pursuit_gain * (want[0] - look[0]) + shake[0],
            look[1] + CAMERA.pursuit_gain * (want[1] - look[1]) + shake[1],
        ];
        shake = [shake[0] * CAMERA.gust_decay, shake[1] * CAMERA.gust_decay];
        let wobble = |k: u32| (value(jitter ^ k, t as f32 / 9.0, 0.0) as f64 - 0.5) * 3.0 * metres_per_px;
        yaw_rate = (yaw_rate * CAMERA.yaw_damping + r.random_range(-0.0015..0.0015))
            .clamp(-CAMERA.max_yaw_rate, CAMERA.max_yaw_rate);
        yaw += yaw_rate + 0.004 * (t as f64 / 150.0).sin();
        let tilt = recipe.max_tilt
            * (0.5 + 0.5 * (t as f64 / 97.0 + 1.3).sin())
            * (value(jitter ^ 9, t as f32 / 200.0, 3.0) as f64);
        cameras.push(CameraPose {
            look_at: [look[0] + wobble(1), look[1] + wobble(2)],
            altitude: h,
            yaw,
            tilt,
        });
    }
    (cameras, events)
}

/// Altitude keyframes between `lo` and `hi`, eased in log space. Keys are
/// 0.6 to 1.4 times a period apart, the period being 100 frames or a quarter
/// of the phase, whichever is shorter, so that a short phase has keys too;
/// both extremes fall on `watched` keys inside the phase, one in each half
/// of them, so that a phase always shows the whole range, never in one jump.
fn altitude_schedule(
    frames: usize,
    lo: f64,
    hi: f64,
    watched: impl Fn(usize) -> bool,
    r: &mut ChaCha8Rng,
) -> Vec<f64> {
    let period = (frames as f64 / 4.0).clamp(4.0, 100.0);
    let mut keys = vec![0usize];
    while *keys.last().unwrap() < frames {
        let gap = (period * r.random_range(0.6..1.4)).round() as usize;
        keys.push(keys.last().unwrap() + gap.max(1));
    }
    let (llo, lhi) = (lo.ln(), hi.ln());
    // The other keys mostly mid-range (the mean of two uniform draws), so
    // that a short phase's typical size stays near the range's middle.
    let mut values: Vec<f64> = keys
        .iter()
        .map(|_| (r.random_range(llo..lhi) + r.random_range(llo..lhi)) / 2.0)
        .collect();
    values[0] = (llo + lhi) / 2.0;
    let inside = |k: &usize| keys[*k] < frames;
    let mut inner: Vec<usize> = (1..keys.len())
        .filter(inside)
        .filter(|&k| watched(keys[k]))
        .collect();
    if inner.len() < 2 {
        inner = (1..keys.len()).filter(inside).collect();
    }
    if inner.len() >= 2 {
        let half = inner.len() / 2;
        let a = inner[r.random_range(0..half)];
        let b = inner[r.random_range(inner.len() - half..inner.len())];
        let (first, second) = if r.random_bool(0.5) {
            (llo, lhi)
        } else {
            (lhi, llo)
        };
        values[a] = first;
        values[b] = second;
    }
    (0..frames)
        .map(|t| {
            let k = keys.partition_point(|&f| f <= t) - 1;
            let span = (keys[k + 1] - keys[k]) as f64;
            let u = (t - keys[k]) as f64 / span;
            let e = u * u * (3.0 - 2.0 * u);
            (values[k] + (values[k + 1] - values[k]) * e).exp()
        })
        .collect()
}
