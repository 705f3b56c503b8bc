//! What moves and stands in the scenes: vehicles, people, animals, boats,
//! crates, buildings, tree canopies, bridges and awnings, each as an
//! appearance ("look") and the sprite painted from it.
//!
//! Target instances are kept out of everything else by construction: a
//! target car is the only vehicle with both a contrasting roof and stripes
//! ([`CarLook::is_signature`]), a target person the only one with both a cap
//! and a backpack ([`PersonLook::is_signature`]). Distractors and pretraining
//! objects are drawn from the other looks, so no seed can reproduce a target.

use super::noise::{fbm, value};
use super::sprite::{blend, ellipse, rounded_box, shade, Painter, Sprite};
use rand::Rng;

/// An sRGB colour in `[0, 1]`.
pub type Colour = [f32; 3];

/// Vehicle body types.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VehicleKind {
    /// A sedan or hatchback.
    Car,
    /// A van (long roof, short bonnet).
    Van,
    /// A lorry: cab and cargo box.
    Truck,
    /// A bus.
    Bus,
}

/// The appearance of one vehicle.
#[derive(Clone, Debug, PartialEq)]
pub struct CarLook {
    /// Body type.
    pub kind: VehicleKind,
    /// Length and width, metres.
    pub size: [f32; 2],
    /// Paint.
    pub body: Colour,
    /// A roof of another colour.
    pub roof: Option<Colour>,
    /// Two stripes along the bonnet, roof and boot.
    pub stripes: Option<Colour>,
    /// Two roof-rack bars.
    pub roof_rack: bool,
}

const CAR_PAINTS: [Colour; 10] = [
    [0.86, 0.87, 0.88], // white
    [0.93, 0.93, 0.92], // bright white
    [0.62, 0.64, 0.66], // silver
    [0.40, 0.41, 0.43], // grey
    [0.08, 0.08, 0.09], // black
    [0.10, 0.16, 0.35], // dark blue
    [0.55, 0.07, 0.07], // red
    [0.20, 0.28, 0.22], // dark green
    [0.52, 0.45, 0.36], // beige
    [0.30, 0.45, 0.70], // light blue
];

const TARGET_PAINTS: [Colour; 5] = [
    [0.78, 0.10, 0.08], // red
    [0.92, 0.72, 0.08], // yellow
    [0.90, 0.40, 0.06], // orange
    [0.05, 0.45, 0.50], // teal
    [0.12, 0.30, 0.75], // blue
];

impl CarLook {
    /// True for the look only target cars have: a contrasting roof and stripes.
    pub fn is_signature(&self) -> bool {
        self.roof.is_some() && self.stripes.is_some()
    }

    /// The target car: a saloon in a distinctive paint with a contrasting
    /// roof and stripes.
    pub fn target(rng: &mut impl Rng) -> Self {
        let body = TARGET_PAINTS[rng.random_range(0..TARGET_PAINTS.len())];
        let light = luma(body) > 0.4;
        Self {
            kind: VehicleKind::Car,
            size: [rng.random_range(4.4..4.8), rng.random_range(1.8..1.9)],
            body,
            roof: Some(if light {
                [0.07, 0.07, 0.08]
            } else {
                [0.9, 0.9, 0.9]
            }),
            stripes: Some(if light {
                [0.07, 0.07, 0.08]
            } else {
                [0.95, 0.95, 0.95]
            }),
            roof_rack: rng.random_bool(0.5),
        }
    }

    /// A car of nearly the target's colour that differs in its details (no
    /// stripes or no contrasting roof, another size, rack or not).
    pub fn distractor_of(target: &CarLook, rng: &mut impl Rng) -> Self {
        let mut look = Self::random(rng);
        look.kind = if rng.random_bool(0.8) {
            VehicleKind::Car
        } else {
            VehicleKind::Van
        };
        look.size = default_size(look.kind, rng);
        look.body = target
            .body
            .map(|c| (c * rng.random_range(0.85..1.12)).clamp(0.0, 1.0));
        // One of the target's two accents, never both.
        if rng.random_bool(0.5) {
            (look.roof, look.stripes) = (target.roof, None);
        } else {
            (look.roof, look.stripes) = (None, target.stripes);
        }
        look
    }

    /// An ordinary vehicle (never a signature look).
    pub fn random(rng: &mut impl Rng) -> Self {
        let kind = match rng.random_range(0..20) {
            0..=13 => VehicleKind::Car,
            14..=16 => VehicleKind::Van,
            17..=18 => VehicleKind::Truck,
            _ => VehicleKind::Bus,
        };
        let body = CAR_PAINTS[rng.random_range(0..CAR_PAINTS.len())].map(|c| c * rng.random_range(0.9..1.08));
        let accent = if luma(body) > 0.4 {
            [0.08, 0.08, 0.09]
        } else {
            [0.88, 0.88, 0.88]
        };
        let (roof, stripes) = match rng.random_range(0..10) {
            0 => (Some(accent), None),
            1 => (None, Some(accent)),
            _ => (None, None),
        };
        Self {
            kind,
            size: default_size(kind, rng),
            body,
            roof,
            stripes,
            roof_rack: rng.random_bool(0.15),
        }
    }

    /// The top view of the vehicle, front towards `+u`.
    pub fn sprite(&self) -> Sprite {
        let [len, wid] = self.size;
        let (hl, hw) = (len / 2.0, wid / 2.0);
        let mut p = Painter::new([len + 0.4, wid + 0.5], 32.0);
        let body = self.body;
        let glass = [0.07, 0.09, 0.11];
        // Lateral curvature: the body's flanks are darker than its spine.
        let curved = move |c: Colour| move |_u: f32, v: f32| shade(c, 1.08 - 0.35 * (v / hw).powi(2));
        p.fill(
            |u, v| rounded_box(u, v, [0.0, 0.0], [hl, hw], 0.35 * hw),
            curved(body),
            1.0,
        );
        // Mirrors stick out beside the windscreen.
        if self.kind == VehicleKind::Car || self.kind == VehicleKind::Van {
            let mu = if self.kind == VehicleKind::Car {
                0.2 * len
            } else {
                0.33 * len
            };
            p.fill(
                |u, v| ellipse(u, v.abs(), [mu, hw + 0.05], [0.1, 0.12]),
                |_, _| shade(body, 0.7),
                1.0,
            );
        }
        match self.kind {
            VehicleKind::Car => {
                let screen = (0.26 * len, 0.08 * len);
                let roof_end = -0.24 * len;
                p.fill(
                    |u, v| {
                        rounded_box(
                            u,
                            v,
                            [(screen.0 + roof_end) / 2.0 - 0.1, 0.0],
                            [(screen.0 - roof_end) / 2.0 + 0.15, hw - 0.12],
                            0.25,
                        )
                    },
                    |u, _| blend(glass, [0.25, 0.3, 0.35], ((u - screen.1) * 2.0).clamp(0.0, 0.6)),
                    1.0,
                );
                let roof = self.roof.unwrap_or(body);
                p.fill(
                    |u, v| {
                        rounded_box(
                            u,
                            v,
                            [(screen.1 + roof_end) / 2.0 + 0.05, 0.0],
                            [(screen.1 - roof_end) / 2.0 - 0.1, hw - 0.22],
                            0.2,
                        )
                    },
                    curved(roof),
                    1.0,
                );
                // Bonnet crease lines.
                p.fill(
                    |u, v| (v.abs() - 0.35 * hw).abs() - 0.02 + (u - screen.0).min(0.0).abs() * 10.0,
                    |_, _| shade(body, 0.8),
                    0.6,
                );
            }
            VehicleKind::Van => {
                p.fill(
                    |u, v| rounded_box(u, v, [0.36 * len, 0.0], [0.06 * len, hw - 0.12], 0.15),
                    |_, _| glass,
                    1.0,
                );
                let roof = self.roof.unwrap_or(shade(body, 1.04));
                p.fill(
                    |u, v| rounded_box(u, v, [-0.08 * len, 0.0], [0.4 * len, hw - 0.15], 0.15),
                    curved(roof),
                    1.0,
                );
            }
            VehicleKind::Truck => {
                p.fill(
                    |u, v| rounded_box(u, v, [0.41 * len, 0.0], [0.03 * len, hw - 0.15], 0.1),
                    |_, _| glass,
                    1.0,
                );
                let cargo = if luma(body) > 0.5 {
                    [0.85, 0.85, 0.83]
                } else {
                    shade(body, 1.2)
                };
                p.fill(
                    |u, v| rounded_box(u, v, [-0.12 * len, 0.0], [0.37 * len, hw], 0.05),
                    move |u, _| shade(cargo, 0.95 + 0.05 * ((u * 3.0).sin())),
                    1.0,
                );
            }
            VehicleKind::Bus => {
                p.fill(
                    |u, v| rounded_box(u, v, [0.0, 0.0], [hl - 0.3, hw - 0.2], 0.3),
                    |_, _| shade(body, 1.1),
                    1.0,
                );
                for k in 0..3 {
                    let c = [(-0.3 + 0.3 * k as f32) * len, 0.0];
                    p.fill(
                        |u, v| rounded_box(u, v, c, [0.6, 0.5], 0.1),
                        |_, _| [0.55, 0.56, 0.58],
                        1.0,
                    );
                }
            }
        }
        if let Some(stripe) = self.stripes {
            p.fill(
                |u, v| (v.abs() - 0.2 * hw).abs() - 0.1 * hw + (u.abs() - hl + 0.1).max(0.0) * 10.0,
                |_, _| stripe,
                0.95,
            );
        }
        if self.roof_rack {
            for du in [-0.12 * len, 0.0] {
                p.fill(
                    |u, v| rounded_box(u, v, [du, 0.0], [0.04, hw - 0.1], 0.02),
                    |_, _| [0.1, 0.1, 0.1],
                    1.0,
                );
            }
        }
        // Head and tail lights at the corners.
        p.fill(
            |u, v| rounded_box(u, v.abs(), [hl - 0.06, hw - 0.28], [0.05, 0.18], 0.04),
            |_, _| [0.95, 0.95, 0.88],
            1.0,
        );
        p.fill(
            |u, v| rounded_box(u, v.abs(), [-hl + 0.05, hw - 0.25], [0.04, 0.2], 0.03),
            |_, _| [0.6, 0.05, 0.05],
            1.0,
        );
        p.finish(if self.kind == VehicleKind::Car { 1.5 } else { 2.8 })
    }
}

fn default_size(kind: VehicleKind, rng: &mut impl Rng) -> [f32; 2] {
    match kind {
        VehicleKind::Car => [rng.random_range(3.9..4.9), rng.random_range(1.7..1.9)],
        VehicleKind::Van => [rng.random_range(4.8..5.6), rng.random_range(1.9..2.1)],
        VehicleKind::Truck => [rng.random_range(7.0..10.0), rng.random_range(2.3..2.5)],
        VehicleKind::Bus => [rng.random_range(11.0..12.5), 2.5],
    }
}

/// Relative luminance, for picking contrasting accents.
pub fn luma(c: Colour) -> f32 {
    0.3 * c[0] + 0.59 * c[1] + 0.11 * c[2]
}

/// The appearance of one person seen from above.
#[derive(Clone, Debug, PartialEq)]
pub struct PersonLook {
    /// Shirt or jacket (shoulders and arms).
    pub shirt: Colour,
    /// Trousers (legs).
    pub trousers: Colour,
    /// Hair (top of the head).
    pub hair: Colour,
    /// A cap over the hair.
    pub cap: Option<Colour>,
    /// A backpack on the back.
    pub backpack: Option<Colour>,
    /// Shoulder width, metres.
    pub shoulders: f32,
}

const CLOTHES: [Colour; 12] = [
    [0.08, 0.08, 0.1],
    [0.85, 0.85, 0.85],
    [0.15, 0.2, 0.4],
    [0.35, 0.35, 0.37],
    [0.5, 0.1, 0.1],
    [0.2, 0.35, 0.2],
    [0.55, 0.45, 0.3],
    [0.25, 0.4, 0.6],
    [0.6, 0.55, 0.5],
    [0.7, 0.3, 0.1],
    [0.4, 0.2, 0.35],
    [0.75, 0.7, 0.2],
];

const HAIR: [Colour; 4] = [
    [0.08, 0.06, 0.05],
    [0.3, 0.2, 0.1],
    [0.55, 0.45, 0.3],
    [0.6, 0.6, 0.6],
];

impl PersonLook {
    /// True for the look only target people have: a cap and a backpack.
    pub fn is_signature(&self) -> bool {
        self.cap.is_some() && self.backpack.is_some()
    }

    /// The target person: a bright jacket, a cap and a backpack.
    pub fn target(rng: &mut impl Rng) -> Self {
        let shirt = [
            [0.85, 0.12, 0.1],
            [0.95, 0.55, 0.05],
            [0.1, 0.5, 0.85],
            [0.9, 0.85, 0.15],
        ][rng.random_range(0..4)];
        Self {
            shirt,
            trousers: [0.12, 0.14, 0.2],
            hair: HAIR[rng.random_range(0..HAIR.len())],
            cap: Some([0.95, 0.95, 0.95]),
            backpack: Some([0.1, 0.1, 0.1]),
            shoulders: rng.random_range(0.44..0.5),
        }
    }

    /// A person dressed like the target with one accessory missing or changed.
    pub fn distractor_of(target: &PersonLook, rng: &mut impl Rng) -> Self {
        let mut look = Self::random(rng);
        look.shirt = target
            .shirt
            .map(|c| (c * rng.random_range(0.85..1.1)).clamp(0.0, 1.0));
        if rng.random_bool(0.5) {
            (look.cap, look.backpack) = (target.cap, None);
        } else {
            (look.cap, look.backpack) = (None, target.backpack);
        }
        look
    }

    /// An ordinary person (never a signature look).
    pub fn random(rng: &mut impl Rng) -> Self {
        let pick = |rng: &mut _| CLOTHES[Rng::random_range(rng, 0..CLOTHES.len())];
        let (cap, backpack) = match rng.random_range(0..8) {
            0 => (Some(pick(rng)), None),
            1 | 2 => (None, Some(pick(rng))),
            _ => (None, None),
        };
        Self {
            shirt: pick(rng),
            trousers: pick(rng),
            hair: HAIR[rng.random_range(0..HAIR.len())],
            cap,
            backpack,
            shoulders: rng.random_range(0.38..0.5),
        }
    }

    /// The top view at walking phase `gait` in `[0, 1)` (legs and arms swing
    /// with `stride` metres), facing `+u`.
    pub fn sprite(&self, gait: f32, stride: f32) -> Sprite {
        let mut p = Painter::new([1.0, 0.8], 64.0);
        let swing = (gait * std::f32::consts::TAU).sin() * stride;
        let hs = self.shoulders / 2.0;
        for (side, phase) in [(-1.0f32, 1.0f32), (1.0, -1.0)] {
            let foot = swing * phase;
            let c = [foot / 2.0, side * 0.09];
            p.fill(
                |u, v| ellipse(u, v, c, [0.08 + foot.abs() / 2.0, 0.065]),
                |_, _| self.trousers,
                1.0,
            );
            p.fill(
                |u, v| ellipse(u, v, [foot + 0.04 * foot.signum(), side * 0.09], [0.07, 0.05]),
                |_, _| [0.1, 0.09, 0.08],
                1.0,
            );
            let hand = -foot * 0.7;
            p.fill(
                |u, v| {
                    ellipse(
                        u,
                        v,
                        [hand / 2.0, side * (hs + 0.02)],
                        [0.06 + hand.abs() / 2.0, 0.05],
                    )
                },
                |_, _| shade(self.shirt, 0.85),
                1.0,
            );
        }
        let shirt = self.shirt;
        p.fill(
            |u, v| ellipse(u, v, [0.0, 0.0], [0.13, hs]),
            move |u, _| shade(shirt, 1.0 + u * 1.2),
            1.0,
        );
        if let Some(pack) = self.backpack {
            p.fill(
                |u, v| rounded_box(u, v, [-0.13, 0.0], [0.08, 0.14], 0.04),
                |_, _| pack,
                1.0,
            );
        }
        p.fill(
            |u, v| ellipse(u, v, [0.02, 0.0], [0.11, 0.095]),
            |_, _| self.hair,
            1.0,
        );
        if let Some(cap) = self.cap {
            p.fill(|u, v| ellipse(u, v, [0.02, 0.0], [0.1, 0.09]), |_, _| cap, 1.0);
            p.fill(
                |u, v| ellipse(u, v, [0.12, 0.0], [0.06, 0.08]),
                |_, _| shade(cap, 0.8),
                1.0,
            );
        }
        p.finish(1.7)
    }
}

/// A tree canopy of about `radius` metres lit from `sun` (a unit ground
/// vector towards the sun), drawn unrotated so its lighting stays right.
pub fn canopy_sprite(seed: u32, radius: f32, sun: [f32; 2], green: Colour) -> Sprite {
    let mut p = Painter::new([2.6 * radius, 2.6 * radius], 12.0);
    let edge = move |u: f32, v: f32| {
        let wobble = 0.78 + 0.4 * fbm(seed, u / 1.3 + 50.0, v / 1.3, 3);
        (u * u + v * v).sqrt() - radius * wobble
    };
    p.fill(
        edge,
        move |u, v| {
            let r = (u * u + v * v).sqrt().max(1e-3);
            let lit = (u * sun[0] + v * sun[1]) / r * (r / radius).min(1.0);
            let clumps = fbm(seed ^ 0x55, u / 0.7, v / 0.7, 3);
            let leaves = value(seed ^ 0x99, u / 0.18, v / 0.18);
            shade(green, 0.55 + 0.35 * lit + 0.5 * clumps + 0.2 * leaves)
        },
        1.0,
    );
    p.finish(radius * 1.8)
}

/// An overpass deck `length` metres long (along `+u`) and `width` wide: two
/// lanes with markings between concrete parapets.
pub fn bridge_sprite(length: f32, width: f32) -> Sprite {
    let mut p = Painter::new([length, width + 0.2], 8.0);
    let hw = width / 2.0;
    p.fill(
        |u, v| rounded_box(u, v, [0.0, 0.0], [length / 2.0, hw], 0.0),
        |u, v| {
            let grain = value(77, u * 3.0, v * 3.0);
            let joint = if (u.rem_euclid(15.0)) < 0.25 { 0.75 } else { 1.0 };
            shade([0.27, 0.27, 0.28], (0.9 + 0.2 * grain) * joint)
        },
        1.0,
    );
    p.fill(
        |u, v| v.abs() - 0.08 + if u.rem_euclid(9.0) < 4.5 { 0.0 } else { 1.0 },
        |_, _| [0.85, 0.85, 0.8],
        1.0,
    );
    p.fill(
        |_, v| (v.abs() - (hw - 1.0)).abs() - 0.07,
        |_, _| [0.85, 0.85, 0.8],
        1.0,
    );
    p.fill(
        |_, v| (v.abs() - (hw - 0.25)).abs() - 0.25,
        |_, v| {
            if v > 0.0 {
                [0.72, 0.71, 0.68]
            } else {
                [0.58, 0.57, 0.55]
            }
        },
        1.0,
    );
    p.finish(6.0)
}

/// A market-stall or shelter roof of `size` metres, striped canvas or plain.
pub fn awning_sprite(rng: &mut impl Rng, size: [f32; 2]) -> Sprite {
    let mut p = Painter::new([size[0] + 0.2, size[1] + 0.2], 16.0);
    let a = CLOTHES[rng.random_range(0..CLOTHES.len())];
    let b = if rng.random_bool(0.5) {
        [0.92, 0.92, 0.9]
    } else {
        a
    };
    let half = [size[0] / 2.0, size[1] / 2.0];
    p.fill(
        |u, v| rounded_box(u, v, [0.0, 0.0], half, 0.05),
        move |u, v| {
            let stripe = if (u * 2.0).rem_euclid(1.0) < 0.5 { a } else { b };
            shade(stripe, 0.8 + 0.3 * (v / half[1]).abs())
        },
        1.0,
    );
    p.finish(2.6)
}

/// A boat seen from above: a pointed hull, a deck and often a cabin.
pub fn boat_sprite(rng: &mut impl Rng) -> Sprite {
    let len: f32 = rng.random_range(4.0..12.0);
    let wid = len * rng.random_range(0.3..0.4);
    let mut p = Painter::new([len + 0.3, wid + 0.3], 24.0);
    let hull = if rng.random_bool(0.6) {
        [0.9, 0.9, 0.9]
    } else {
        CLOTHES[rng.random_range(0..CLOTHES.len())]
    };
    let (hl, hw) = (len / 2.0, wid / 2.0);
    // The hull narrows towards the bow (+u).
    let hull_sdf = move |u: f32, v: f32| {
        let taper = 1.0 - ((u / hl + 0.2).max(0.0) / 1.2).powi(2);
        v.abs() - hw * taper.max(0.0) + (u.abs() - hl).max(0.0)
    };
    p.fill(hull_sdf, |_, _| hull, 1.0);
    p.fill(move |u, v| hull_sdf(u, v) + 0.15, |_, _| [0.55, 0.42, 0.3], 1.0);
    if rng.random_bool(0.7) {
        let cabin = rng.random_range(0.2..0.35) * len;
        p.fill(
            |u, v| rounded_box(u, v, [-0.05 * len, 0.0], [cabin / 2.0, 0.6 * hw], 0.2),
            |_, _| [0.92, 0.92, 0.92],
            1.0,
        );
        p.fill(
            |u, v| {
                rounded_box(
                    u,
                    v,
                    [-0.05 * len + cabin / 2.0 - 0.1, 0.0],
                    [0.12, 0.55 * hw],
                    0.05,
                )
            },
            |_, _| [0.1, 0.12, 0.15],
            1.0,
        );
    }
    p.finish(1.2)
}

/// A four-legged animal (cow, horse, sheep or dog) seen from above.
pub fn animal_sprite(rng: &mut impl Rng) -> Sprite {
    let (len, wid, coat, patches) = match rng.random_range(0..4) {
        0 => (2.2, 0.8, [0.1, 0.08, 0.07], true),   // cow
        1 => (2.3, 0.65, [0.4, 0.25, 0.15], false), // horse
        2 => (1.2, 0.7, [0.88, 0.86, 0.8], false),  // sheep
        _ => (0.8, 0.3, [0.6, 0.45, 0.25], false),  // dog
    };
    let mut p = Painter::new([len + 0.4, wid + 0.3], 40.0);
    let (hl, hw) = (len / 2.0, wid / 2.0);
    let seed: u32 = rng.random();
    p.fill(
        |u, v| ellipse(u, v, [-0.05 * hl, 0.0], [0.78 * hl, hw]),
        move |u, v| {
            if patches && fbm(seed, u * 2.0, v * 2.0, 2) > 0.55 {
                [0.92, 0.9, 0.88]
            } else {
                shade(coat, 1.0 + 0.2 * (1.0 - (v / hw).abs()))
            }
        },
        1.0,
    );
    p.fill(
        |u, v| ellipse(u, v, [0.8 * hl, 0.0], [0.2 * hl, 0.45 * hw]),
        move |_, _| shade(coat, 0.9),
        1.0,
    );
    p.finish(wid * 1.5)
}

/// A shipping container, pallet or crate: a box with ribs across it.
pub fn container_sprite(rng: &mut impl Rng) -> Sprite {
    let (size, rib) = if rng.random_bool(0.5) {
        ([if rng.random_bool(0.5) { 6.1 } else { 12.2 }, 2.44], 0.3)
    } else {
        ([rng.random_range(0.8..2.0), rng.random_range(0.8..1.5)], 0.15)
    };
    let colour = [
        [0.6, 0.15, 0.1],
        [0.1, 0.3, 0.55],
        [0.2, 0.45, 0.25],
        [0.7, 0.55, 0.2],
        [0.55, 0.4, 0.25],
        [0.8, 0.8, 0.78],
    ][rng.random_range(0..6)];
    let mut p = Painter::new([size[0] + 0.2, size[1] + 0.2], 24.0);
    p.fill(
        |u, v| rounded_box(u, v, [0.0, 0.0], [size[0] / 2.0, size[1] / 2.0], 0.03),
        move |u, _| shade(colour, 0.88 + 0.12 * ((u / rib) * std::f32::consts::PI).sin()),
        1.0,
    );
    p.finish(if size[1] > 2.0 { 2.6 } else { 1.0 })
}

/// A building roof (gabled or flat with plant), `size` metres, lit from `sun`.
pub fn building_sprite(rng: &mut impl Rng, size: [f32; 2], sun: [f32; 2], heading: f32) -> Sprite {
    let roof = [
        [0.55, 0.25, 0.17],
        [0.35, 0.36, 0.38],
        [0.22, 0.22, 0.24],
        [0.45, 0.33, 0.24],
        [0.7, 0.7, 0.68],
    ][rng.random_range(0..5)];
    let gabled = rng.random_bool(0.6);
    let mut p = Painter::new([size[0] + 0.3, size[1] + 0.3], 10.0);
    // The sun in the sprite's frame, to light the two roof slopes.
    let (s, c) = heading.sin_cos();
    let sun_v = -s * sun[0] + c * sun[1];
    let half = [size[0] / 2.0, size[1] / 2.0];
    let seed: u32 = rng.random();
    p.fill(
        |u, v| rounded_box(u, v, [0.0, 0.0], half, 0.1),
        move |u, v| {
            let grain = 0.9 + 0.2 * value(seed, u * 2.0, v * 2.0);
            if gabled {
                let slope = if v > 0.0 {
                    1.0 + 0.25 * sun_v
                } else {
                    1.0 - 0.25 * sun_v
                };
                let tiles = if (v * 3.0).rem_euclid(1.0) < 0.15 {
                    0.9
                } else {
                    1.0
                };
                shade(roof, slope * grain * tiles)
            } else {
                shade(roof, grain)
            }
        },
        1.0,
    );
    if !gabled {
        for _ in 0..rng.random_range(1..4) {
            let c = [
                rng.random_range(-0.3..0.3) * size[0],
                rng.random_range(-0.3..0.3) * size[1],
            ];
            p.fill(
                |u, v| rounded_box(u, v, c, [0.8, 0.6], 0.05),
                |_, _| [0.6, 0.6, 0.62],
                1.0,
            );
        }
    }
    p.finish(rng.random_range(4.0..9.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn only_targets_have_the_signature_look() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let car = CarLook::target(&mut rng);
        let person = PersonLook::target(&mut rng);
        assert!(car.is_signature() && person.is_signature());
        for _ in 0..300 {
            assert!(!CarLook::random(&mut rng).is_signature());
            assert!(!CarLook::distractor_of(&car, &mut rng).is_signature());
            assert!(!PersonLook::random(&mut rng).is_signature());
            assert!(!PersonLook::distractor_of(&person, &mut rng).is_signature());
        }
    }

    #[test]
    fn car_sprite_covers_the_car() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let look = CarLook::target(&mut rng);
        let s = look.sprite();
        let area = look.size[0] * look.size[1];
        assert!(
            s.area > 0.85 * area && s.area < 1.1 * area,
            "{} vs {area}",
            s.area
        );
    }
}
