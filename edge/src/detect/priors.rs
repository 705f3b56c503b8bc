//! SSD default boxes ("priors"): a fixed set of anchor boxes per feature map
//! cell, the reference frame the detector's box offsets are relative to.
//!
//! Feature map `k` of `m` has boxes of scale `s_k` (a fraction of the input
//! side) at aspect ratios 1 and `r, 1/r` for each listed `r`, plus one extra
//! square box of scale `s'_k = sqrt(s_k s_{k+1})` (Liu et al. 2016, Sec. 2.2).
//! Cell `(i, j)` of an `f x f` map is centred at `((j + 0.5) / f, (i + 0.5) / f)`.

/// A default box in input-relative units: centre `cx, cy` and size `w, h`, all
/// in `[0, 1]`.
pub type Prior = [f32; 4];

/// The default boxes of one feature map.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorLayer {
    /// Side of the (square) feature map, in cells.
    pub size: usize,
    /// Scale `s_k` of the aspect-ratio boxes, as a fraction of the input side.
    pub scale: f64,
    /// Scale `s_{k+1}` of the next map, which sets the extra square box.
    pub next_scale: f64,
    /// Aspect ratios besides 1; each `r` adds the boxes `r` and `1 / r`.
    pub ratios: Vec<f64>,
}

impl PriorLayer {
    /// Number of default boxes per cell: 1, the extra square box, and two per
    /// listed ratio.
    pub fn boxes_per_cell(&self) -> usize {
        2 + 2 * self.ratios.len()
    }
}

/// The default boxes of a whole detector, feature map by feature map.
#[derive(Clone, Debug, PartialEq)]
pub struct PriorConfig {
    /// One entry per feature map the heads read, finest first.
    pub layers: Vec<PriorLayer>,
}

impl PriorConfig {
    /// SSD300's list (Caffe / ssd.pytorch): maps 38, 19, 10, 5, 3, 1 with box
    /// sizes 30, 60, 111, 162, 213, 264 (and 315 for the last extra box) of a
    /// 300 px input, ratios {2} on the first and last two maps, {2, 3} elsewhere:
    /// 8732 boxes.
    pub fn ssd300() -> Self {
        Self::ssd300_maps([30.0, 60.0, 111.0, 162.0, 213.0, 264.0, 315.0])
    }

    /// SSD300's maps and ratios with boxes from 12 px of the 300 px input
    /// (12, 24, 48, 96, 160, 230, and 300 for the last extra box), for
    /// targets seen from altitude: on the built-in test phases SSD300's
    /// sizes fit 20 % (car-chaser) and 0 % (person-finder) of the targets at
    /// the matching IoU, these 34 % and 11 % (`inspect --seq`), with the same
    /// number of boxes and head shapes.
    pub fn small_targets() -> Self {
        Self::ssd300_maps([12.0, 24.0, 48.0, 96.0, 160.0, 230.0, 300.0])
    }

    /// [`PriorConfig::small_targets`] behind one finer map, 75 x 75 cells
    /// (4 px of a 300 px input) of boxes from 6 px at ratios 1 and 2: with the
    /// built-in test phases' targets of 9-114 px (car-chaser) and 3-41 px
    /// (person-finder) in 720 px frames, a default box fits 68 % and 53 % of
    /// them at the matching IoU, against 34 % and 11 %. 31 232 boxes.
    pub fn fine_targets() -> Self {
        let mut config = Self::small_targets();
        config.layers.insert(
            0,
            PriorLayer {
                size: 75,
                scale: 6.0 / 300.0,
                next_scale: 12.0 / 300.0,
                ratios: vec![2.0],
            },
        );
        config
    }

    /// These boxes for the same layers on an input `factor` times the side
    /// they were designed for, whose maps have the sides `sizes`: every box
    /// keeps its size in input pixels (a `1 / factor` fraction of the
    /// input), so weights trained for the smaller input keep their meaning.
    ///
    /// # Panics
    /// When `sizes` has not one side per map.
    pub fn on_larger_input(mut self, factor: f64, sizes: &[usize]) -> Self {
        assert_eq!(sizes.len(), self.layers.len(), "one side per map");
        for (layer, &size) in self.layers.iter_mut().zip(sizes) {
            layer.size = size;
            layer.scale /= factor;
            layer.next_scale /= factor;
        }
        self
    }

    /// SSD300's six maps and ratios with box sizes `sizes` (pixels of a 300 px
    /// input; the last one only sets the extra square box of the last map).
    fn ssd300_maps(sizes: [f64; 7]) -> Self {
        let maps = [38, 19, 10, 5, 3, 1];
        let layers = maps
            .iter()
            .enumerate()
            .map(|(k, &size)| PriorLayer {
                size,
                scale: sizes[k] / 300.0,
                next_scale: sizes[k + 1] / 300.0,
                ratios: if k == 0 || k >= 4 {
                    vec![2.0]
                } else {
                    vec![2.0, 3.0]
                },
            })
            .collect();
        Self { layers }
    }

    /// The SSD paper's regular scales: `s_k = s_min + (s_max - s_min) (k - 1) / (m - 1)`
    /// for the `m` maps of side `sizes`, every map with ratios {2, 3}
    /// (`s_{m+1}` continues the same progression).
    pub fn regular(sizes: &[usize], s_min: f64, s_max: f64) -> Self {
        let m = sizes.len();
        let step = if m > 1 {
            (s_max - s_min) / (m - 1) as f64
        } else {
            0.0
        };
        let scale = |k: usize| s_min + step * k as f64;
        let layers = sizes
            .iter()
            .enumerate()
            .map(|(k, &size)| PriorLayer {
                size,
                scale: scale(k),
                next_scale: scale(k + 1).min(1.0),
                ratios: vec![2.0, 3.0],
            })
            .collect();
        Self { layers }
    }

    /// Total number of default boxes.
    pub fn count(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.size * l.size * l.boxes_per_cell())
            .sum()
    }

    /// All default boxes, map by map, row by row, cell by cell, in the order
    /// of [`PriorLayer::boxes_per_cell`]: square, extra square, then `r, 1/r`
    /// per ratio. This is the order the heads' channels are read in.
    ///
    /// Boxes are clipped to the input: a border box keeps only its inside
    /// part, so its centre moves inwards.
    pub fn generate(&self) -> Vec<Prior> {
        let mut priors = Vec::with_capacity(self.count());
        for layer in &self.layers {
            let f = layer.size as f64;
            let extra = (layer.scale * layer.next_scale).sqrt();
            let mut shapes = vec![(layer.scale, layer.scale), (extra, extra)];
            for &r in &layer.ratios {
                let s = r.sqrt();
                shapes.push((layer.scale * s, layer.scale / s));
                shapes.push((layer.scale / s, layer.scale * s));
            }
            for i in 0..layer.size {
                for j in 0..layer.size {
                    let (cx, cy) = ((j as f64 + 0.5) / f, (i as f64 + 0.5) / f);
                    priors.extend(shapes.iter().map(|&(w, h)| clipped(cx, cy, w, h)));
                }
            }
        }
        priors
    }
}

/// The part of the box centred at `cx, cy` of size `w, h` inside `[0, 1]^2`,
/// back in centre form.
fn clipped(cx: f64, cy: f64, w: f64, h: f64) -> Prior {
    let (x0, x1) = ((cx - w / 2.0).max(0.0), (cx + w / 2.0).min(1.0));
    let (y0, y1) = ((cy - h / 2.0).max(0.0), (cy + h / 2.0).min(1.0));
    [
        ((x0 + x1) / 2.0) as f32,
        ((y0 + y1) / 2.0) as f32,
        (x1 - x0) as f32,
        (y1 - y0) as f32,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ssd300_and_small_targets_have_8732_boxes() {
        for (config, smallest) in [
            (PriorConfig::ssd300(), 30.0),
            (PriorConfig::small_targets(), 12.0),
        ] {
            let per_cell: Vec<usize> = config.layers.iter().map(PriorLayer::boxes_per_cell).collect();
            assert_eq!(per_cell, [4, 6, 6, 6, 4, 4]);
            assert_eq!(config.count(), 8732);
            assert_eq!(config.generate().len(), 8732);
            assert!((config.layers[0].scale * 300.0 - smallest).abs() < 1e-9);
        }
    }

    #[test]
    fn fine_targets_add_a_75_map_of_6_px_boxes_in_front() {
        let (fine, small) = (PriorConfig::fine_targets(), PriorConfig::small_targets());
        assert_eq!(fine.layers[1..], small.layers[..]);
        assert_eq!((fine.layers[0].size, fine.layers[0].boxes_per_cell()), (75, 4));
        assert!((fine.layers[0].scale * 300.0 - 6.0).abs() < 1e-9);
        assert_eq!(fine.layers[0].next_scale, small.layers[0].scale);
        assert_eq!(fine.count(), 75 * 75 * 4 + 8732);
        assert_eq!(fine.generate().len(), 31_232);
    }

    #[test]
    fn regular_scales_follow_the_paper() {
        let config = PriorConfig::regular(&[10, 5, 3], 0.2, 0.9);
        let scales: Vec<f64> = config.layers.iter().map(|l| l.scale).collect();
        for (s, want) in scales.iter().zip([0.2, 0.55, 0.9]) {
            assert!((s - want).abs() < 1e-12, "{scales:?}");
        }
        assert_eq!(config.layers[2].next_scale, 1.0);
        assert_eq!(config.count(), (100 + 25 + 9) * 6);
    }

    #[test]
    fn centres_and_shapes_of_an_inner_cell() {
        let config = PriorConfig {
            layers: vec![PriorLayer {
                size: 4,
                scale: 0.2,
                next_scale: 0.45,
                ratios: vec![2.0],
            }],
        };
        let priors = config.generate();
        assert_eq!(priors.len(), 16 * 4);
        // Cell (row 1, column 2) is the 7th cell: centre (2.5 / 4, 1.5 / 4).
        let cell = &priors[6 * 4..7 * 4];
        for p in cell {
            assert!(
                (p[0] - 0.625).abs() < 1e-6 && (p[1] - 0.375).abs() < 1e-6,
                "{p:?}"
            );
        }
        assert!((cell[0][2] - 0.2).abs() < 1e-6 && (cell[0][3] - 0.2).abs() < 1e-6);
        assert!((cell[1][2] - 0.3).abs() < 1e-6, "extra box is sqrt(0.2 * 0.45)");
        let r = 2f32.sqrt();
        assert!((cell[2][2] - 0.2 * r).abs() < 1e-6 && (cell[2][3] - 0.2 / r).abs() < 1e-6);
        assert!((cell[3][2] - 0.2 / r).abs() < 1e-6 && (cell[3][3] - 0.2 * r).abs() < 1e-6);
    }

    #[test]
    fn border_boxes_are_clipped_to_the_input() {
        let priors = PriorConfig::ssd300().generate();
        for p in &priors {
            let (x0, x1) = (p[0] - p[2] / 2.0, p[0] + p[2] / 2.0);
            let (y0, y1) = (p[1] - p[3] / 2.0, p[1] + p[3] / 2.0);
            assert!(
                x0 >= -1e-6 && y0 >= -1e-6 && x1 <= 1.0 + 1e-6 && y1 <= 1.0 + 1e-6,
                "{p:?}"
            );
            assert!(p[2] > 0.0 && p[3] > 0.0);
        }
        // The last map's single cell: its ratio-2 box (0.88 * sqrt 2 wide)
        // would pass the left and right borders, so it is cut to the full width.
        let wide = priors[8732 - 2];
        assert_eq!(&wide[..3], &[0.5, 0.5, 1.0]);
        assert!((wide[3] - 0.88 / 2f32.sqrt()).abs() < 1e-6);
        // The first map's corner cell: the 30 px box centred at 3.9 px is cut to 0..18.9 px.
        let corner = priors[0];
        let side = (0.5 / 38.0 + 0.05) as f32;
        assert!(
            (corner[2] - side).abs() < 1e-6 && (corner[0] - side / 2.0).abs() < 1e-6,
            "{corner:?}"
        );
    }
}
