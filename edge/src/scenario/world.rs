//! The ground: a town of roads, fields, parks, houses, car parks, forest and
//! water, rasterised once into a mip-mapped terrain texture, plus the props
//! (sprites standing in it: parked cars, tree canopies, bridges, awnings)
//! that are drawn per frame so that they can hide what passes beneath.
//!
//! The layout is a jittered grid of roads; every block between roads gets a
//! land use. Each texel's colour is a pure function of its position (the
//! block's use, jittered lattices of houses and trees, noise), so the raster
//! is filled in parallel with no stamping order to get wrong.

use super::actors::{canopy_sprite, CarLook};
use super::noise::{fbm, lattice, noise_seed, rng, value};
use super::sprite::{blend, shade, Sprite};
use super::texture::{premultiplied, Texture, Wrap};
use rand::Rng;
use rayon::prelude::*;

/// What a block between roads is used for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LandUse {
    /// Crops in rows.
    Field,
    /// Lawn with scattered trees and gravel paths.
    Park,
    /// Houses with gardens.
    Residential,
    /// An asphalt car park with bays.
    Parking,
    /// Bare earth.
    Dirt,
    /// Closed canopy.
    Forest,
    /// A paved square.
    Plaza,
    /// A pond with a sandy shore.
    Water,
}

const LAND_USES: [LandUse; 8] = [
    LandUse::Field,
    LandUse::Park,
    LandUse::Residential,
    LandUse::Parking,
    LandUse::Dirt,
    LandUse::Forest,
    LandUse::Plaza,
    LandUse::Water,
];

/// How a world looks: its size, density and light.
#[derive(Clone, Debug)]
pub struct WorldStyle {
    /// Side of the square world, metres.
    pub size: f64,
    /// Terrain texels per metre.
    pub texels_per_metre: f64,
    /// Range of distances between parallel roads, metres.
    pub block: (f64, f64),
    /// Carriageway width, metres.
    pub road_width: f64,
    /// Pavement width on each side, metres.
    pub sidewalk: f64,
    /// Lane markings and zebra crossings.
    pub markings: bool,
    /// Relative weights of the land uses, in [`LandUse`] order
    /// (Field, Park, Residential, Parking, Dirt, Forest, Plaza, Water).
    pub land_use: [f32; 8],
    /// Chance per 10 m of pavement of a street tree (an occluding prop).
    pub street_trees: f64,
    /// Share of car-park bays with a parked vehicle.
    pub parked: f64,
    /// Unit ground vector towards the sun.
    pub sun: [f32; 2],
    /// Shadow length per metre of height (1 / tan of the sun's elevation).
    pub shadow: f32,
    /// Grass colour (season).
    pub grass: [f32; 3],
}

/// Where a sprite stands in the world.
#[derive(Clone, Debug)]
pub struct Prop {
    /// Index into [`World::sprites`].
    pub sprite: usize,
    /// Centre, metres.
    pub position: [f64; 2],
    /// Direction of the sprite's `+u`, radians from east towards south.
    pub heading: f64,
    /// Drawn above moving things (canopies, bridges) rather than below.
    pub above: bool,
    /// Index into [`World::sprites`] of its shadow's silhouette, once
    /// [`World::cast_shadows`] has run.
    pub shadow: Option<usize>,
}

/// A generated world.
pub struct World {
    /// The style it was made with.
    pub style: WorldStyle,
    /// The terrain raster (texel `i, j` covers metres `i / tpm .. (i+1) / tpm`).
    pub terrain: Texture,
    /// Positions of the north-south roads (their centre lines' `x`), sorted.
    pub roads_x: Vec<f64>,
    /// Positions of the east-west roads (their centre lines' `y`), sorted.
    pub roads_y: Vec<f64>,
    /// The sprites props refer to.
    pub sprites: Vec<Sprite>,
    /// Static sprites, in drawing order.
    pub props: Vec<Prop>,
    layout: Layout,
}

/// The pure description of the ground that texels are computed from.
struct Layout {
    seed: u32,
    roads_x: Vec<f64>,
    roads_y: Vec<f64>,
    uses: Vec<LandUse>,
    style: WorldStyle,
}

const TREE_CELL: f64 = 9.0;
const FOREST_CELL: f64 = 5.0;
const HOUSE_HEIGHT: f64 = 6.0;
const TREE_HEIGHT: f64 = 8.0;

impl World {
    /// Generates the world for `seed`, rasterising the terrain in parallel.
    pub fn generate(style: WorldStyle, seed: u64) -> Self {
        let mut r = rng(&[seed, 0x0a11]);
        let roads = |r: &mut rand_chacha::ChaCha8Rng| {
            let mut at = r.random_range(style.block.0 * 0.3..style.block.0);
            let mut out = Vec::new();
            while at < style.size {
                out.push(at);
                at += r.random_range(style.block.0..style.block.1);
            }
            out
        };
        let roads_x = roads(&mut r);
        let roads_y = roads(&mut r);
        let total: f32 = style.land_use.iter().sum();
        let uses = (0..(roads_x.len() + 1) * (roads_y.len() + 1))
            .map(|_| {
                let mut pick = r.random_range(0.0..total.max(1e-6));
                for (k, w) in style.land_use.iter().enumerate() {
                    if pick < *w {
                        return LAND_USES[k];
                    }
                    pick -= w;
                }
                LandUse::Park
            })
            .collect();
        let layout = Layout {
            seed: noise_seed(&[seed, 0x7e77]),
            roads_x: roads_x.clone(),
            roads_y: roads_y.clone(),
            uses,
            style: style.clone(),
        };
        let side = (style.size * style.texels_per_metre).round() as usize;
        let tpm = style.texels_per_metre;
        let texels: Vec<[u8; 4]> = (0..side * side)
            .into_par_iter()
            .with_min_len(side)
            .map(|k| {
                let (x, y) = (((k % side) as f64 + 0.5) / tpm, ((k / side) as f64 + 0.5) / tpm);
                premultiplied(layout.colour(x, y), 1.0)
            })
            .collect();
        let mut world = Self {
            terrain: Texture::new(side, side, texels, Wrap::Mirror),
            roads_x,
            roads_y,
            sprites: Vec::new(),
            props: Vec::new(),
            style,
            layout,
        };
        world.plant_props(seed);
        world
    }

    /// The land use at ground point `x, y` (`None` on a road or pavement).
    pub fn land_use(&self, x: f64, y: f64) -> Option<LandUse> {
        let l = &self.layout;
        let edge = l.style.road_width / 2.0 + l.style.sidewalk;
        (nearest(&l.roads_x, x).0 > edge && nearest(&l.roads_y, y).0 > edge).then(|| l.block_use(x, y))
    }

    /// True when `x, y` is on a carriageway.
    pub fn on_road(&self, x: f64, y: f64) -> bool {
        let hw = self.style.road_width / 2.0;
        nearest(&self.roads_x, x).0 < hw || nearest(&self.roads_y, y).0 < hw
    }

    /// Adds a sprite and returns its index for [`Prop::sprite`].
    pub fn add_sprite(&mut self, sprite: Sprite) -> usize {
        self.sprites.push(sprite);
        self.sprites.len() - 1
    }

    /// Gives every prop its shadow silhouette (shared between props with the
    /// same sprite and heading). Run after the last prop is added.
    pub fn cast_shadows(&mut self) {
        let mut made: std::collections::HashMap<(usize, i64), usize> = std::collections::HashMap::new();
        let (sun, reach) = (self.style.sun, self.style.shadow);
        for k in 0..self.props.len() {
            let p = &self.props[k];
            if p.shadow.is_some() {
                continue;
            }
            let key = (p.sprite, (p.heading * 1e4).round() as i64);
            let index = match made.get(&key) {
                Some(&i) => i,
                None => {
                    let silhouette = self.sprites[p.sprite].shadow_silhouette(p.heading, sun, reach);
                    let i = self.add_sprite(silhouette);
                    made.insert(key, i);
                    i
                }
            };
            self.props[k].shadow = Some(index);
        }
    }

    /// Street trees along the pavements and parked vehicles in car parks.
    fn plant_props(&mut self, seed: u64) {
        let mut r = rng(&[seed, 0x9409]);
        let style = self.style.clone();
        let sun = style.sun;
        let canopies: Vec<usize> = (0..6)
            .map(|k| {
                let green = shade(style.grass, r.random_range(0.5..0.75));
                let green = blend(green, [0.12, 0.22, 0.08], 0.5);
                self.add_sprite(canopy_sprite(
                    noise_seed(&[seed, k]),
                    r.random_range(3.0..5.5),
                    sun,
                    green,
                ))
            })
            .collect();
        let offset = style.road_width / 2.0 + style.sidewalk + 0.8;
        for (vertical, lines) in [(true, self.roads_x.clone()), (false, self.roads_y.clone())] {
            for line in lines {
                let mut along = r.random_range(0.0..10.0);
                while along < style.size {
                    if r.random_bool(style.street_trees.clamp(0.0, 1.0)) {
                        let side = if r.random_bool(0.5) { offset } else { -offset };
                        let position = if vertical {
                            [line + side, along]
                        } else {
                            [along, line + side]
                        };
                        let sprite = canopies[r.random_range(0..canopies.len())];
                        self.props.push(Prop {
                            sprite,
                            position,
                            heading: 0.0,
                            above: true,
                            shadow: None,
                        });
                    }
                    along += r.random_range(8.0..13.0);
                }
            }
        }
        // Parked vehicles fill the bays the terrain paints (see `Layout::parking`).
        let bay = 2.6;
        let looks: Vec<usize> = (0..12)
            .map(|_| self.add_sprite(CarLook::random(&mut r).sprite()))
            .collect();
        for j in 0..=self.roads_y.len() {
            for i in 0..=self.roads_x.len() {
                let (x0, x1, y0, y1) = self.layout.block_bounds(i, j);
                let (x0, x1, y0, y1) = (x0.max(0.0), x1.min(style.size), y0.max(0.0), y1.min(style.size));
                if self.layout.uses[j * (self.roads_x.len() + 1) + i] != LandUse::Parking {
                    continue;
                }
                let mut y = y0 + 3.0;
                while y + 5.0 < y1 {
                    let mut x = x0 + 2.0;
                    while x + bay < x1 {
                        if r.random_bool(style.parked.clamp(0.0, 1.0)) {
                            let heading =
                                if r.random_bool(0.5) { 1.0 } else { -1.0 } * std::f64::consts::FRAC_PI_2;
                            let sprite = looks[r.random_range(0..looks.len())];
                            let position = [x + bay / 2.0, y + 2.5 + r.random_range(-0.2..0.2)];
                            self.props.push(Prop {
                                sprite,
                                position,
                                heading,
                                above: false,
                                shadow: None,
                            });
                        }
                        x += bay;
                    }
                    y += 12.0;
                }
            }
        }
    }
}

/// Distance from `v` to the nearest of the sorted `lines`, and that line.
fn nearest(lines: &[f64], v: f64) -> (f64, f64) {
    let i = lines.partition_point(|&l| l < v);
    let mut best = (f64::INFINITY, f64::NAN);
    for k in [i.wrapping_sub(1), i] {
        if let Some(&l) = lines.get(k) {
            if (v - l).abs() < best.0 {
                best = ((v - l).abs(), l);
            }
        }
    }
    best
}

impl Layout {
    fn block_index(&self, x: f64, y: f64) -> (usize, usize) {
        (
            self.roads_x.partition_point(|&l| l < x),
            self.roads_y.partition_point(|&l| l < y),
        )
    }

    fn block_use(&self, x: f64, y: f64) -> LandUse {
        let (i, j) = self.block_index(x, y);
        self.uses[j * (self.roads_x.len() + 1) + i]
    }

    /// The usable rectangle of block `i, j` (inside the pavements).
    fn block_bounds(&self, i: usize, j: usize) -> (f64, f64, f64, f64) {
        let edge = self.style.road_width / 2.0 + self.style.sidewalk;
        let lo = |lines: &[f64], k: usize| if k == 0 { -1e4 } else { lines[k - 1] + edge };
        let hi = |lines: &[f64], k: usize| lines.get(k).map_or(1e4, |l| l - edge);
        (
            lo(&self.roads_x, i),
            hi(&self.roads_x, i),
            lo(&self.roads_y, j),
            hi(&self.roads_y, j),
        )
    }

    /// The terrain colour at `x, y`, shadows of houses and trees included.
    fn colour(&self, x: f64, y: f64) -> [f32; 3] {
        let s = &self.style;
        let (dx, _) = nearest(&self.roads_x, x);
        let (dy, _) = nearest(&self.roads_y, y);
        let hw = s.road_width / 2.0;
        let (fx, fy) = (x as f32, y as f32);
        if dx < hw || dy < hw {
            return self.road(x, y, dx, dy);
        }
        if dx < hw + s.sidewalk || dy < hw + s.sidewalk {
            let kerb = (dx.min(dy) - hw) < 0.25;
            let slab = (fx / 1.5).fract() < 0.04 || (fy / 1.5).fract() < 0.04;
            let tone = 0.9 + 0.15 * value(self.seed ^ 3, fx * 2.0, fy * 2.0);
            let c = if kerb {
                [0.7, 0.7, 0.68]
            } else {
                [0.58, 0.57, 0.55]
            };
            return shade(c, if slab { tone * 0.85 } else { tone });
        }
        let (base, height) = self.block_surface(x, y);
        if height > 0.0 {
            return base;
        }
        let block = self.block_index(x, y);
        if !matches!(
            self.uses[block.1 * (self.roads_x.len() + 1) + block.0],
            LandUse::Residential | LandUse::Park | LandUse::Forest
        ) {
            return base;
        }
        // Shadowed when something tall stands between the point and the sun.
        let reach = s.shadow as f64;
        let mut dark = 1.0f32;
        for (h, k) in [(HOUSE_HEIGHT, 0.5), (TREE_HEIGHT * 0.6, 0.55)] {
            let (sx, sy) = (x + s.sun[0] as f64 * reach * h, y + s.sun[1] as f64 * reach * h);
            if self.block_index(sx, sy) == block && self.caster_height(sx, sy) >= h * 0.99 {
                dark = dark.min(k);
            }
        }
        shade(base, dark)
    }

    fn road(&self, x: f64, y: f64, dx: f64, dy: f64) -> [f32; 3] {
        let s = &self.style;
        let (fx, fy) = (x as f32, y as f32);
        let grain = 0.88
            + 0.12 * value(self.seed ^ 5, fx * 4.0, fy * 4.0)
            + 0.12 * fbm(self.seed ^ 6, fx / 9.0, fy / 9.0, 3);
        let asphalt = shade([0.24, 0.24, 0.25], grain);
        let hw = s.road_width / 2.0;
        if !s.markings || (dx < hw && dy < hw) {
            return asphalt;
        }
        // Across/along coordinates of the road this texel is on.
        let (across, along, cross_gap) = if dx < hw { (dx, y, dy) } else { (dy, x, dx) };
        let paint = shade([0.86, 0.86, 0.82], 0.9 + 0.1 * grain);
        let zebra = cross_gap > hw + s.sidewalk + 0.5 && cross_gap < hw + s.sidewalk + 3.5;
        let marked = if cross_gap < hw + s.sidewalk + 4.0 {
            zebra && (across % 1.0) < 0.5 && across < hw - 0.3
        } else {
            let centre = across < 0.08 && along.rem_euclid(9.0) < 3.0;
            let edge = (across - (hw - 0.35)).abs() < 0.08;
            centre || edge
        };
        if marked {
            paint
        } else {
            asphalt
        }
    }

    /// A block's colour at `x, y` and the height of what stands there.
    fn block_surface(&self, x: f64, y: f64) -> ([f32; 3], f64) {
        let s = &self.style;
        let (fx, fy) = (x as f32, y as f32);
        let (i, j) = self.block_index(x, y);
        let block = (j * (self.roads_x.len() + 1) + i) as u32;
        let bseed = self.seed ^ block.wrapping_mul(0x9e37_79b9);
        let variation = 0.82 + 0.3 * fbm(self.seed ^ 11, fx / 14.0, fy / 14.0, 3);
        let fine = 0.92 + 0.16 * value(self.seed ^ 12, fx * 3.0, fy * 3.0);
        // Lush and dry patches tens of metres wide, as real lawns and verges have.
        let dry = ((fbm(self.seed ^ 13, fx / 45.0, fy / 45.0, 3) - 0.45) * 2.5).clamp(0.0, 1.0);
        let clumps = 0.9 + 0.2 * value(self.seed ^ 14, fx / 1.7, fy / 1.7);
        let grass = shade(
            blend(s.grass, [0.5, 0.47, 0.28], dry * 0.7),
            variation * fine * clumps,
        );
        match self.uses[block as usize] {
            LandUse::Field => {
                let angle = lattice(bseed, 1, 0) * std::f32::consts::PI;
                let (sa, ca) = angle.sin_cos();
                let d = fx * ca + fy * sa;
                let rows = 0.5 + 0.5 * (d * std::f32::consts::TAU / 0.8).sin();
                let crop = match (lattice(bseed, 2, 0) * 3.0) as u32 {
                    0 => [0.3, 0.45, 0.16],
                    1 => [0.72, 0.63, 0.36],
                    _ => [0.42, 0.5, 0.2],
                };
                let soil = [0.42, 0.33, 0.24];
                let tramline = (d.rem_euclid(18.0) - 9.0).abs() < 0.35;
                let density = 0.55 + 0.45 * fbm(bseed, fx / 25.0, fy / 25.0, 3);
                let c = if tramline {
                    soil
                } else {
                    blend(soil, crop, (rows * 0.6 + 0.4) * density)
                };
                (shade(c, fine * (0.9 + 0.2 * variation - 0.1)), 0.0)
            }
            LandUse::Park | LandUse::Residential => self.garden(x, y, bseed, grass),
            LandUse::Parking => {
                let (x0, _, y0, _) = self.block_bounds(i, j);
                let (bx, by) = (x - x0 - 2.0, (y - y0 - 3.0).rem_euclid(12.0));
                let line = (by < 5.0 && bx.rem_euclid(2.6) < 0.1) || (by - 5.0).abs() < 0.06;
                let asphalt = shade([0.3, 0.3, 0.31], fine * variation);
                (
                    if line && bx > 0.0 {
                        [0.8, 0.8, 0.78]
                    } else {
                        asphalt
                    },
                    0.0,
                )
            }
            LandUse::Dirt => {
                let ruts = (value(bseed, fx / 3.0, fy / 40.0) - 0.5).abs() < 0.04;
                let c = shade([0.5, 0.4, 0.3], variation * fine * if ruts { 0.85 } else { 1.0 });
                (c, 0.0)
            }
            LandUse::Forest => {
                let hit = self.crown(x, y, FOREST_CELL, 1.0, 2.4..3.6, bseed);
                let c = hit.map_or_else(|| shade(grass, 0.45), |hit| self.crown_colour(x, y, hit));
                (c, TREE_HEIGHT)
            }
            LandUse::Plaza => {
                let tile = lattice(bseed, (fx * 2.0).floor() as i32, (fy * 2.0).floor() as i32);
                let joint = (fx * 2.0).fract() < 0.06 || (fy * 2.0).fract() < 0.06;
                let c = blend([0.62, 0.58, 0.52], [0.5, 0.45, 0.42], tile);
                (shade(c, if joint { 0.8 } else { fine }), 0.0)
            }
            LandUse::Water => {
                let (x0, x1, y0, y1) = self.block_bounds(i, j);
                let inset = (x - x0).min(x1 - x).min(y - y0).min(y1 - y) as f32;
                let shore = inset + 6.0 * (fbm(bseed, fx / 12.0, fy / 12.0, 3) - 0.5);
                let c = if shore < 4.0 {
                    grass
                } else if shore < 6.0 {
                    [0.62, 0.56, 0.42]
                } else {
                    let ripple = 0.94 + 0.1 * value(bseed, fx * 0.8, fy * 3.0);
                    shade(
                        blend(
                            [0.14, 0.24, 0.26],
                            [0.08, 0.14, 0.16],
                            ((shore - 6.0) / 15.0).min(1.0),
                        ),
                        ripple,
                    )
                };
                (c, 0.0)
            }
        }
    }

    /// Lawn with gravel paths (parks) or houses on lots (residential), and
    /// scattered trees.
    fn garden(&self, x: f64, y: f64, bseed: u32, grass: [f32; 3]) -> ([f32; 3], f64) {
        let (fx, fy) = (x as f32, y as f32);
        let (i, j) = self.block_index(x, y);
        let residential = self.uses[j * (self.roads_x.len() + 1) + i] == LandUse::Residential;
        if residential {
            let (u, v, half, h) = self.lot(x, y, i, j, bseed);
            if u.abs() < half[0] && v.abs() < half[1] {
                let roof = [
                    [0.55, 0.26, 0.18],
                    [0.36, 0.37, 0.4],
                    [0.25, 0.24, 0.25],
                    [0.5, 0.38, 0.28],
                ][(h * 4.0) as usize % 4];
                // Gabled along the long side: the slope facing the sun is brighter.
                let (ridge_dist, toward_sun) = if half[0] > half[1] {
                    (v, v as f32 * -self.style.sun[1])
                } else {
                    (u, u as f32 * -self.style.sun[0])
                };
                let slope = if toward_sun < 0.0 { 1.12 } else { 0.8 };
                let ridge = if ridge_dist.abs() < 0.15 { 0.85 } else { 1.0 };
                let tiles = 0.93 + 0.07 * ((ridge_dist as f32 * 9.0).sin());
                // Every roof weathers differently; eaves are darker.
                let own = 0.85 + 0.3 * lattice(bseed ^ 0x51, (h * 1e4) as i32, 0);
                let eave = if (half[0] - u.abs()).min(half[1] - v.abs()) < 0.3 {
                    0.75
                } else {
                    1.0
                };
                return (
                    shade(
                        roof,
                        slope * ridge * tiles * own * eave * (0.95 + 0.1 * value(bseed, fx, fy)),
                    ),
                    HOUSE_HEIGHT,
                );
            }
            if u.abs() < 1.4 && v > half[1] {
                return ([0.52, 0.5, 0.47], 0.0);
            }
        } else {
            // Two meandering gravel paths cross each park.
            let wave = |a: f32, b: f32, k: i32| {
                (b - 12.0 * (a / 23.0 + lattice(bseed, k, 9) * 6.0).sin()).rem_euclid(47.0)
            };
            if wave(fx, fy, 1) < 2.2 || wave(fy, fx, 2) < 2.2 {
                return (
                    shade([0.6, 0.55, 0.45], 0.9 + 0.2 * value(bseed, fx * 4.0, fy * 4.0)),
                    0.0,
                );
            }
        }
        let density = if residential { 0.25 } else { 0.45 };
        match self.crown(x, y, TREE_CELL, density, 2.0..4.5, bseed) {
            Some(hit) => (self.crown_colour(x, y, hit), TREE_HEIGHT),
            None => {
                let mown = if residential {
                    1.0
                } else {
                    0.96 + 0.08 * ((fx / 3.0).floor() % 2.0)
                };
                (shade(grass, mown), 0.0)
            }
        }
    }

    /// The lot of a residential block around `x, y`: position in it `u, v`
    /// (metres from its centre), the house's half size, and the lot's hash.
    fn lot(&self, x: f64, y: f64, i: usize, j: usize, bseed: u32) -> (f64, f64, [f64; 2], f32) {
        let (x0, _, y0, _) = self.block_bounds(i, j);
        let lot = [16.0 + 6.0 * lattice(bseed, 3, 0) as f64, 20.0];
        let (lx, ly) = ((x - x0) / lot[0], (y - y0) / lot[1]);
        let h = lattice(bseed, lx.floor() as i32, ly.floor() as i32);
        let (u, v) = ((lx.fract() - 0.5) * lot[0], (ly.fract() - 0.5) * lot[1]);
        (
            u,
            v,
            [
                lot[0] * (0.28 + 0.1 * h as f64),
                lot[1] * (0.25 + 0.08 * h as f64),
            ],
            h,
        )
    }

    /// The height of whatever stands at `x, y` (house, tree, or 0), without
    /// its colour: what shadow tests need.
    fn caster_height(&self, x: f64, y: f64) -> f64 {
        let edge = self.style.road_width / 2.0 + self.style.sidewalk;
        if nearest(&self.roads_x, x).0 < edge || nearest(&self.roads_y, y).0 < edge {
            return 0.0;
        }
        let (i, j) = self.block_index(x, y);
        let block = (j * (self.roads_x.len() + 1) + i) as u32;
        let bseed = self.seed ^ block.wrapping_mul(0x9e37_79b9);
        match self.uses[block as usize] {
            LandUse::Forest => TREE_HEIGHT,
            LandUse::Residential => {
                let (u, v, half, _) = self.lot(x, y, i, j, bseed);
                if u.abs() < half[0] && v.abs() < half[1] {
                    HOUSE_HEIGHT
                } else if self.crown(x, y, TREE_CELL, 0.25, 2.0..4.5, bseed).is_some() {
                    TREE_HEIGHT
                } else {
                    0.0
                }
            }
            LandUse::Park if self.crown(x, y, TREE_CELL, 0.45, 2.0..4.5, bseed).is_some() => TREE_HEIGHT,
            _ => 0.0,
        }
    }

    /// The tree crown over `x, y` on a jittered lattice of `cell` metres (a
    /// crown in a `density` share of cells): its normalised distance from
    /// the crown's centre, offset direction and tone.
    fn crown(
        &self,
        x: f64,
        y: f64,
        cell: f64,
        density: f32,
        radius: std::ops::Range<f32>,
        seed: u32,
    ) -> Option<(f32, f32, f32, f32)> {
        let (gx, gy) = ((x / cell).floor() as i32, (y / cell).floor() as i32);
        let mut best: Option<(f32, f32, f32, f32)> = None;
        for cy in gy - 1..=gy + 1 {
            for cx in gx - 1..=gx + 1 {
                if lattice(seed ^ 0x3c, cx, cy) >= density {
                    continue;
                }
                let px = (cx as f32 + 0.2 + 0.6 * lattice(seed ^ 0x4d, cx, cy)) * cell as f32;
                let py = (cy as f32 + 0.2 + 0.6 * lattice(seed ^ 0x5e, cx, cy)) * cell as f32;
                let r = radius.start + (radius.end - radius.start) * lattice(seed ^ 0x6f, cx, cy);
                let (ux, uy) = (x as f32 - px, y as f32 - py);
                let d = (ux * ux + uy * uy).sqrt() / r;
                if d < 1.0 && best.is_none_or(|b| d < b.0) {
                    best = Some((d, ux / r, uy / r, lattice(seed ^ 0x7a, cx, cy)));
                }
            }
        }
        best
    }

    /// The colour of a crown found by [`Layout::crown`]: lit on the sun's side, leafy.
    fn crown_colour(&self, x: f64, y: f64, (d, ux, uy, tone): (f32, f32, f32, f32)) -> [f32; 3] {
        let s = &self.style;
        let lit = ux * s.sun[0] + uy * s.sun[1];
        let leaves = value(self.seed ^ 21, x as f32 * 3.5, y as f32 * 3.5);
        let clumps = fbm(self.seed ^ 22, x as f32 / 0.9, y as f32 / 0.9, 2);
        let base = blend(shade(s.grass, 0.55), [0.1, 0.2, 0.07], 0.3 + 0.4 * tone);
        shade(
            base,
            (0.8 + 0.45 * lit) * (0.6 + 0.35 * clumps + 0.25 * leaves) * (1.0 - 0.3 * d * d),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(crate) fn small_style() -> WorldStyle {
        WorldStyle {
            size: 120.0,
            texels_per_metre: 1.0,
            block: (40.0, 60.0),
            road_width: 8.0,
            sidewalk: 2.0,
            markings: true,
            land_use: [1.0; 8],
            street_trees: 0.5,
            parked: 0.5,
            sun: [0.6, -0.8],
            shadow: 0.8,
            grass: [0.3, 0.42, 0.18],
        }
    }

    #[test]
    fn world_is_deterministic_with_roads_and_props() {
        let a = World::generate(small_style(), 4);
        let b = World::generate(small_style(), 4);
        assert_eq!(a.terrain.texel(33, 71), b.terrain.texel(33, 71));
        assert!(!a.roads_x.is_empty() && !a.props.is_empty());
        let x = a.roads_x[0];
        assert!(a.on_road(x, 10.0) && a.land_use(x, 10.0).is_none());
        let c = World::generate(small_style(), 5);
        let differs = (0..120).any(|i| a.terrain.texel(i, i) != c.terrain.texel(i, i));
        assert!(differs);
    }
}
