//! Scenario-level tests on small canvases and coarse terrain, so they stay
//! fast; the timeline tests use full-length plans (planning rasterises nothing).

use super::objects::render_object_scene;
use super::*;

fn small(name: ScenarioName, phase: Phase, seed: u64, frames: usize) -> Scenario {
    let spec = ScenarioSpec {
        frames,
        width: 96,
        height: 96,
        detail: 0.08,
        ..ScenarioSpec::new(name, phase, seed)
    };
    Scenario::new(spec).expect("valid spec")
}

#[test]
fn same_seed_gives_identical_frames_and_truth() {
    let a = small(ScenarioName::CarChaser, Phase::Train, 7, 6);
    let b = small(ScenarioName::CarChaser, Phase::Train, 7, 6);
    let c = small(ScenarioName::CarChaser, Phase::Train, 8, 6);
    for i in [0, 5] {
        let (fa, fb) = (a.render(i), b.render(i));
        assert_eq!(fa.image, fb.image);
        assert_eq!(fa.truth, fb.truth);
    }
    assert_ne!(a.render(0).image, c.render(0).image);
}

#[test]
fn truth_is_the_visible_part_of_the_projected_target() {
    let s = small(ScenarioName::CarChaser, Phase::Train, 3, 8);
    for i in 0..8 {
        let frame = s.render(i);
        match frame.truth {
            Some(b) => {
                assert!(frame.visible >= MIN_VISIBLE);
                assert!(
                    b.x >= 0.0 && b.y >= 0.0 && b.right() <= 96.0 && b.bottom() <= 96.0,
                    "{b:?}"
                );
                // Inside the unoccluded projection of the sprite (a pixel of slack for rounding).
                let p = s
                    .plan()
                    .projected_target(s.world(), i, 96, 96)
                    .expect("in front of the camera");
                assert!(
                    b.x >= p.x.floor() - 1.0 && b.right() <= p.right().ceil() + 1.0,
                    "{b:?} outside {p:?}"
                );
                assert!(
                    b.y >= p.y.floor() - 1.0 && b.bottom() <= p.bottom().ceil() + 1.0,
                    "{b:?} outside {p:?}"
                );
            }
            None => assert!(frame.visible < MIN_VISIBLE),
        }
    }
}

#[test]
fn look_alikes_are_marked_where_they_are_drawn() {
    let s = small(ScenarioName::CarChaser, Phase::Train, 3, 12);
    let plan = s.plan();
    assert_eq!(
        plan.lookalikes.len(),
        recipe::Recipe::of(ScenarioName::CarChaser, Phase::Train).lookalikes
    );
    let mut marked = 0;
    for i in 0..12 {
        let frame = s.render(i);
        let cam = Camera::new(&plan.cameras[i], 96, 96);
        // Each box lies inside the unoccluded projection of some look-alike.
        for b in &frame.lookalikes {
            let inside = plan.others[plan.lookalikes.clone()].iter().any(|a| {
                let extent = s.world().sprites[a.sprite(i)].extent;
                plan::projected_corners(&cam, &a.poses[i], [extent[0] as f64, extent[1] as f64]).is_some_and(
                    |p| {
                        b.x >= p.x.floor() - 1.0
                            && b.right() <= p.right().ceil() + 1.0
                            && b.y >= p.y.floor() - 1.0
                            && b.bottom() <= p.bottom().ceil() + 1.0
                    },
                )
            });
            assert!(inside, "frame {i}: {b:?} is no look-alike's");
            assert!(
                frame.truth.is_none_or(|t| t.iou(b) < 0.5),
                "frame {i}: {b:?} is the target"
            );
        }
        marked += frame.lookalikes.len();
    }
    // The convoy look-alike drives 12-40 m from the target, so it is in view.
    assert!(marked > 0, "no look-alike in 12 frames");
}

/// A full-length timeline of one phase: its world (coarse terrain, no
/// shadows) and plan.
struct Timeline {
    spec: ScenarioSpec,
    world: World,
    plan: Plan,
}

impl Timeline {
    fn plan(spec: ScenarioSpec) -> Self {
        let (_, world, plan) = plan_timeline(&spec).expect("valid spec");
        Timeline { spec, world, plan }
    }

    /// Whether the target is under an overhead prop's opaque pixels, per
    /// frame.
    fn covered(&self) -> Vec<bool> {
        let world = &self.world;
        let above: Vec<_> = world.props.iter().filter(|q| q.above).collect();
        self.plan
            .target
            .poses
            .iter()
            .map(|pose| {
                above
                    .iter()
                    .any(|q| opaque_at(&world.sprites[q.sprite], q, pose.position))
            })
            .collect()
    }

    fn label(&self) -> String {
        format!(
            "{:?} {:?} seed {}",
            self.spec.name, self.spec.phase, self.spec.seed
        )
    }

    /// The target's projected box (before occlusion) in each 720x720 frame.
    fn projected(&self) -> Vec<Option<BBox>> {
        (0..self.spec.frames)
            .map(|i| self.plan.projected_target(&self.world, i, 720, 720))
            .collect()
    }
}

/// Every phase's full timeline at seeds 1, 2 and 3, planned once (in
/// parallel) for all the tests that look at them; planning rasterises
/// nothing but a coarse terrain and the actors' sprites.
fn timelines() -> &'static [Timeline] {
    static ALL: std::sync::OnceLock<Vec<Timeline>> = std::sync::OnceLock::new();
    ALL.get_or_init(|| {
        let specs: Vec<ScenarioSpec> = (1..=3)
            .flat_map(|seed| {
                ScenarioName::ALL.into_iter().flat_map(move |name| {
                    Phase::ALL.into_iter().map(move |phase| ScenarioSpec {
                        detail: 0.02,
                        ..ScenarioSpec::new(name, phase, seed)
                    })
                })
            })
            .collect();
        specs.into_par_iter().map(Timeline::plan).collect()
    })
}

/// Full-length timelines: the target's projected size spans at least 8x
/// (the person-finder test phase's target staying the smallest), it moves
/// a few pixels per frame most of the time, and jumps far sometimes.
#[test]
fn full_timelines_have_size_range_and_hard_events() {
    let mut mean_log_size = std::collections::HashMap::new();
    for t in timelines() {
        let boxes = t.projected();
        let sizes: Vec<f64> = boxes
            .iter()
            .flatten()
            .filter(|b| b.clip(720.0, 720.0).is_some())
            .map(|b| b.w.max(b.h))
            .collect();
        let (lo, hi) = (
            sizes.iter().copied().fold(f64::INFINITY, f64::min),
            sizes.iter().copied().fold(0.0, f64::max),
        );
        assert!(hi / lo >= 8.0, "{}: sizes {lo:.1}..{hi:.1}", t.label());
        let mean = sizes.iter().map(|s| s.ln()).sum::<f64>() / sizes.len() as f64;
        mean_log_size.insert((t.spec.name, t.spec.phase, t.spec.seed), mean);
        let steps: Vec<f64> = boxes
            .windows(2)
            .filter_map(|w| Some((w[0]?, w[1]?)))
            .map(|(a, b)| {
                let ((ax, ay), (bx, by)) = (a.center(), b.center());
                (ax - bx).hypot(ay - by)
            })
            .collect();
        let mut sorted = steps.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        assert!(median < 8.0, "{}: median motion {median:.1} px/frame", t.label());
        assert!(steps.iter().any(|&d| d > 30.0), "{}: no hard jump", t.label());
    }
    for seed in 1..=3 {
        let size = |phase| mean_log_size[&(ScenarioName::PersonFinder, phase, seed)];
        // A third smaller on average, at least.
        assert!(
            size(Phase::Test) < size(Phase::Train) - 0.4,
            "person-finder seed {seed}: test target {:.1} px, train {:.1} px (geometric means)",
            size(Phase::Test).exp(),
            size(Phase::Train).exp()
        );
    }
}

#[test]
fn phases_differ_but_share_the_target() {
    let train = small(ScenarioName::CarChaser, Phase::Train, 1, 4);
    let test = small(ScenarioName::CarChaser, Phase::Test, 1, 4);
    assert_ne!(train.render(0).image, test.render(0).image);
    assert_ne!(train.plan().target.poses[0], test.plan().target.poses[0]);
    let sprite = |s: &Scenario| s.world().sprites[s.plan().target.sprites[0]].texture.clone();
    let (a, b) = (sprite(&train), sprite(&test));
    assert_eq!((a.width(), a.height()), (b.width(), b.height()));
    for (x, y) in [
        (10, 10),
        (a.width() / 2, a.height() / 2),
        (a.width() - 5, a.height() / 3),
    ] {
        assert_eq!(a.texel(x, y), b.texel(x, y));
    }
}

#[test]
fn object_scenes_have_boxes_matching_their_masks() {
    let a = render_object_scene(1, 4, 128, 128);
    let b = render_object_scene(1, 4, 128, 128);
    assert_eq!(a.image, b.image);
    assert!(!a.objects.is_empty());
    let max_label = a.instances.pixels().map(|p| p.0[0]).max().unwrap_or(0) as usize;
    assert_eq!(max_label, a.objects.len());
    for (k, object) in a.objects.iter().enumerate() {
        let label = k as u16 + 1;
        let (mut x0, mut y0, mut x1, mut y1) = (u32::MAX, u32::MAX, 0, 0);
        for (x, y, p) in a.instances.enumerate_pixels() {
            if p.0[0] == label {
                (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x + 1), y1.max(y + 1));
            }
        }
        let mask_box = BBox::from_corners(x0 as f64, y0 as f64, x1 as f64, y1 as f64);
        assert_eq!(object.bbox, mask_box, "object {k}");
    }
}

#[test]
fn bad_requests_are_refused() {
    let spec = ScenarioSpec {
        frames: 0,
        ..ScenarioSpec::new(ScenarioName::PersonFinder, Phase::Test, 1)
    };
    assert!(matches!(Scenario::new(spec), Err(ScenarioError::Invalid(_))));
}

/// Every phase keeps its target on screen and out from under the route's
/// occluders for at least 45 % of its frames, and loses it both ways: off
/// the frame for a while and under an occluder now and then (plan only:
/// projected box at least 30 % inside the frame, not within an overhead
/// prop's cover). The short person-finder test phase once had its whole
/// 20 m walk covered.
/// Whether `prop`'s raster is opaque above ground point `p`: the pixels
/// themselves, not the planner's model of what they hide.
fn opaque_at(sprite: &sprite::Sprite, prop: &world::Prop, p: [f64; 2]) -> bool {
    let (s, c) = prop.heading.sin_cos();
    let (dx, dy) = (p[0] - prop.position[0], p[1] - prop.position[1]);
    let tpm = f64::from(sprite.texels_per_metre);
    let x = tpm * (c * dx + s * dy) + sprite.texture.width() as f64 / 2.0;
    let y = tpm * (-s * dx + c * dy) + sprite.texture.height() as f64 / 2.0;
    sprite.texture.alpha(0, x as f32, y as f32) >= 0.5
}

#[test]
fn overhead_props_hide_the_target_within_the_recipes_budget() {
    // Seed 15's person-finder test phase walks 4 m, then stands for two
    // thirds of the phase under the long side of an awning placed on the
    // walk. Judged by the awning's shorter half-side alone, the planner
    // kept it, and the target was hidden in every frame.
    let seed_15 = Timeline::plan(ScenarioSpec {
        detail: 0.02,
        ..ScenarioSpec::new(ScenarioName::PersonFinder, Phase::Test, 15)
    });
    for t in timelines().iter().chain([&seed_15]) {
        let hidden = t.covered().iter().filter(|&&c| c).count();
        let budget = Recipe::of(t.spec.name, t.spec.phase).max_hidden;
        // The planner's ellipses sit just inside the opaque shapes.
        let most = ((budget + 0.05) * t.spec.frames as f64) as usize;
        assert!(
            hidden <= most,
            "{}: hidden in {hidden} frames, at most {most}",
            t.label()
        );
    }
}

#[test]
fn every_phase_has_its_target_present_often_enough_and_absent_sometimes() {
    for t in timelines() {
        let on_screen: Vec<bool> = t
            .projected()
            .iter()
            .map(|p| {
                p.is_some_and(|b| {
                    b.clip(720.0, 720.0)
                        .is_some_and(|c| c.w * c.h >= MIN_VISIBLE * b.w * b.h)
                })
            })
            .collect();
        let covered = t.covered();
        let frames = t.spec.frames;
        let count = |f: &dyn Fn(usize) -> bool| (0..frames).filter(|&i| f(i)).count();
        let present = count(&|i| on_screen[i] && !covered[i]);
        let off = count(&|i| !on_screen[i]);
        let hidden = count(&|i| on_screen[i] && covered[i]);
        let label = t.label();
        assert!(
            present as f64 >= 0.45 * frames as f64,
            "{label}: target present in {present} of {frames} frames"
        );
        assert!(off >= 10, "{label}: only {off} frames off-screen");
        assert!(hidden >= 1, "{label}: never hidden on screen");
    }
}

#[test]
fn written_files_do_not_depend_on_the_thread_count() {
    let s = small(ScenarioName::PersonFinder, Phase::Test, 5, 4);
    let files = |threads: usize| {
        let dir = tempfile::tempdir().expect("temporary folder");
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool")
            .install(|| s.write(dir.path(), |_, _| {}))
            .expect("written");
        let mut files = Vec::new();
        read_tree(dir.path(), &mut files);
        files.sort();
        files
    };
    let (one, two) = (files(1), files(2));
    assert!(one.len() >= 5, "{} files", one.len());
    assert_eq!(one, two);
}

/// Every file under `dir` (recursively), named within its own folder, with its bytes.
fn read_tree(dir: &std::path::Path, out: &mut Vec<(std::path::PathBuf, Vec<u8>)>) {
    for entry in std::fs::read_dir(dir).expect("listed") {
        let path = entry.expect("entry").path();
        if path.is_dir() {
            read_tree(&path, out);
        } else {
            let bytes = std::fs::read(&path).expect("read");
            out.push((path.strip_prefix(dir).expect("inside").to_path_buf(), bytes));
        }
    }
}
