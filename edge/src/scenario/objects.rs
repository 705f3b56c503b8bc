//! Pretraining scenes for the class-agnostic objectness detector and the
//! click segmenter: random towns seen from random altitudes and angles,
//! strewn with many kinds of objects, with each object's visible box and
//! its per-pixel instance mask.
//!
//! Vehicles and people come from [`CarLook::random`] and
//! [`PersonLook::random`], which never produce a target's signature look,
//! so no scenario's target instance appears here.

use super::actors::{
    animal_sprite, boat_sprite, building_sprite, canopy_sprite, container_sprite, CarLook, PersonLook,
};
use super::camera::{Camera, CameraPose, FIELD_OF_VIEW_DEG};
use super::compose::{Canvas, Placement};
use super::effects::{develop, Exposure};
use super::noise::{noise_seed, rng};
use super::world::{LandUse, World, WorldStyle};
use super::MIN_VISIBLE;
use crate::geometry::BBox;
use image::{ImageBuffer, Luma, RgbImage};
use rand::Rng;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// Object categories of the pretraining scenes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ObjectKind {
    /// Cars, vans, lorries, buses.
    Vehicle,
    /// People.
    Person,
    /// Boats on water.
    Boat,
    /// Cattle, horses, sheep, dogs.
    Animal,
    /// Shipping containers, crates, pallets.
    Container,
    /// Free-standing buildings.
    Building,
}

/// One visible object of a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneObject {
    /// Its category.
    pub kind: ObjectKind,
    /// The box of its visible pixels.
    pub bbox: BBox,
}

/// A pretraining scene.
pub struct ObjectScene {
    /// The image.
    pub image: RgbImage,
    /// Instance mask: 0 background, `k + 1` the visible pixels of `objects[k]`.
    pub instances: ImageBuffer<Luma<u16>, Vec<u16>>,
    /// The objects, each visible for at least [`MIN_VISIBLE`] of its area.
    pub objects: Vec<SceneObject>,
}

/// Objects with fewer visible pixels than this are left out of `objects`
/// (and of the mask): too small to be a fair training target.
pub const MIN_PIXELS: usize = 12;

/// Renders scene `index` of the pretraining set of `seed` at `width x height`.
pub fn render_object_scene(seed: u64, index: u64, width: u32, height: u32) -> ObjectScene {
    let (width, height) = (width.max(16), height.max(16));
    let mut r = rng(&[seed, index, 0x0b1e]);
    let focal = width as f64 / (2.0 * (FIELD_OF_VIEW_DEG.to_radians() / 2.0).tan());
    let altitude = (r.random_range(12.0f64.ln()..160.0f64.ln())).exp();
    let ppm = focal / altitude;
    let reach = (width.max(height) as f64 / ppm) * 1.3 + 20.0;
    let sun_angle = r.random_range(0.0..TAU) as f32;
    let style = WorldStyle {
        size: reach,
        texels_per_metre: (ppm * 0.8).clamp(0.5, 16.0),
        block: (r.random_range(30.0..50.0), r.random_range(55.0..100.0)),
        road_width: r.random_range(6.0..10.0),
        sidewalk: r.random_range(0.0..3.0),
        markings: r.random_bool(0.7),
        land_use: std::array::from_fn(|_| r.random_range(0.2..2.0)),
        street_trees: r.random_range(0.0..0.4),
        parked: r.random_range(0.2..0.9),
        sun: [sun_angle.cos(), sun_angle.sin()],
        shadow: r.random_range(0.4..1.8),
        grass: [
            r.random_range(0.25..0.45),
            r.random_range(0.38..0.48),
            r.random_range(0.15..0.25),
        ],
    };
    let mut world = World::generate(style, r.random());
    let pose = CameraPose {
        look_at: [reach / 2.0, reach / 2.0],
        altitude,
        yaw: r.random_range(0.0..TAU),
        tilt: r.random_range(0.0..0.3),
    };
    let cam = Camera::new(&pose, width, height);
    // Objects: kinds chosen to suit the ground they stand on.
    let mut placed: Vec<(ObjectKind, usize, Placement, f64)> = Vec::new();
    for _ in 0..r.random_range(10..45) {
        let (u, v) = (
            r.random_range(0.0..width as f64),
            r.random_range(0.0..height as f64),
        );
        let Some((x, y)) = cam.unproject(u, v) else {
            continue;
        };
        let road_heading = if (world
            .roads_x
            .iter()
            .map(|l| (l - x).abs())
            .fold(f64::INFINITY, f64::min))
            < (world
                .roads_y
                .iter()
                .map(|l| (l - y).abs())
                .fold(f64::INFINITY, f64::min))
        {
            FRAC_PI_2
        } else {
            0.0
        } + if r.random_bool(0.5) { PI } else { 0.0 };
        let free_heading = r.random_range(0.0..TAU);
        let (kind, sprite, heading) = match (world.on_road(x, y), world.land_use(x, y)) {
            (true, _) => (
                ObjectKind::Vehicle,
                CarLook::random(&mut r).sprite(),
                road_heading,
            ),
            (false, None) => person(&mut r, free_heading),
            (_, Some(LandUse::Water)) => (ObjectKind::Boat, boat_sprite(&mut r), free_heading),
            (_, Some(LandUse::Parking)) => match r.random_range(0..4) {
                0 => (ObjectKind::Container, container_sprite(&mut r), road_heading),
                _ => (
                    ObjectKind::Vehicle,
                    CarLook::random(&mut r).sprite(),
                    road_heading + FRAC_PI_2,
                ),
            },
            (_, Some(LandUse::Plaza | LandUse::Residential)) => person(&mut r, free_heading),
            (_, Some(_)) => match r.random_range(0..6) {
                0 | 1 => (ObjectKind::Animal, animal_sprite(&mut r), free_heading),
                2 => (ObjectKind::Container, container_sprite(&mut r), free_heading),
                3 => {
                    let size = [r.random_range(6.0..20.0), r.random_range(5.0..14.0)];
                    (
                        ObjectKind::Building,
                        building_sprite(&mut r, size, world.style.sun, road_heading as f32),
                        road_heading,
                    )
                }
                4 => person(&mut r, free_heading),
                _ => (
                    ObjectKind::Vehicle,
                    CarLook::random(&mut r).sprite(),
                    free_heading,
                ),
            },
        };
        let radius = sprite.extent[0].max(sprite.extent[1]) as f64 / 2.0;
        if placed
            .iter()
            .any(|(_, _, p, rad)| (p.position[0] - x).hypot(p.position[1] - y) < rad + radius)
        {
            continue;
        }
        let index = world.add_sprite(sprite);
        placed.push((
            kind,
            index,
            Placement {
                position: [x, y],
                heading,
            },
            radius,
        ));
    }
    // A few trees over everything, hiding parts of some objects.
    let mut canopies = Vec::new();
    for k in 0..r.random_range(0..6) {
        let (u, v) = (
            r.random_range(0.0..width as f64),
            r.random_range(0.0..height as f64),
        );
        if let Some((x, y)) = cam.unproject(u, v) {
            let green = [0.15, 0.27, 0.1];
            let sprite = world.add_sprite(canopy_sprite(
                noise_seed(&[seed, index, k]),
                r.random_range(2.5..5.0),
                world.style.sun,
                green,
            ));
            canopies.push((
                sprite,
                Placement {
                    position: [x, y],
                    heading: 0.0,
                },
            ));
        }
    }
    let mut canvas = Canvas::new(width, height);
    canvas.terrain(&world, &cam, noise_seed(&[seed, index, 1]));
    let (sun, reach) = (world.style.sun, world.style.shadow);
    for (_, sprite, at, _) in &placed {
        canvas.shadow(&cam, &world.sprites[*sprite], *at, sun, reach, 0.5);
    }
    for (k, (_, sprite, at, _)) in placed.iter().enumerate() {
        canvas.draw(&cam, &world.sprites[*sprite], *at, Some(k as u16 + 1));
    }
    for (sprite, at) in &canopies {
        canvas.shadow(&cam, &world.sprites[*sprite], *at, sun, reach, 0.5);
        canvas.draw(&cam, &world.sprites[*sprite], *at, Some(0));
    }
    // Keep the objects visible enough; renumber their mask labels in order.
    let mut relabel = vec![0u16; placed.len() + 1];
    let mut objects = Vec::new();
    let extents = canvas.labelled_extents(placed.len() as u16);
    for (k, ((kind, sprite, at, _), extent)) in placed.iter().zip(extents).enumerate() {
        let Some((bbox, count)) = extent else {
            continue;
        };
        let ppm = cam.pixels_per_metre(at.position[0], at.position[1]);
        let area = world.sprites[*sprite].area as f64 * ppm * ppm;
        if count >= MIN_PIXELS && count as f64 >= MIN_VISIBLE * area {
            objects.push(SceneObject { kind: *kind, bbox });
            relabel[k + 1] = objects.len() as u16;
        }
    }
    let mask: Vec<u16> = canvas.labels.iter().map(|&l| relabel[l as usize]).collect();
    let exposure = Exposure {
        gain: r.random_range(0.8..1.15),
        tint: [r.random_range(0.95..1.1), 1.0, r.random_range(0.85..1.05)],
        clouds: r.random_range(0.0..0.4),
        cloud_seed: r.random(),
        cloud_drift: [0.0, 0.0],
        altitude: altitude as f32,
        noise: r.random_range(1.0..4.0),
        noise_seed: r.random(),
    };
    ObjectScene {
        image: develop(&canvas, &cam, &exposure),
        instances: ImageBuffer::from_raw(width, height, mask).expect("mask has one label per pixel"),
        objects,
    }
}

fn person(r: &mut impl Rng, heading: f64) -> (ObjectKind, super::sprite::Sprite, f64) {
    let look = PersonLook::random(r);
    (
        ObjectKind::Person,
        look.sprite(r.random_range(0.0..1.0), 0.22),
        heading,
    )
}
