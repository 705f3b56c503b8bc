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

/// Full-length timelines: the target's projected size spans at least 8x,
/// it leaves the frame for a while, moves a few pixels per frame most of
/// the time, and jumps far sometimes.
#[test]
#[ignore = "known failure (issue 2 open): person-finder test's target size spans only ~2x (16.5..34.8 px) instead of 8x; its 156 frames get too few altitude keyframes"]
fn full_timelines_have_size_range_absences_and_hard_events() {
    for name in ScenarioName::ALL {
        for phase in Phase::ALL {
            let spec = ScenarioSpec {
                detail: 0.02,
                ..ScenarioSpec::new(name, phase, DEFAULT_SEED)
            };
            let s = Scenario::new(spec).expect("valid spec");
            let boxes: Vec<Option<BBox>> = (0..spec.frames)
                .map(|i| s.plan().projected_target(s.world(), i, 720, 720))
                .collect();
            let on_screen: Vec<&BBox> = boxes
                .iter()
                .flatten()
                .filter(|b| b.clip(720.0, 720.0).is_some())
                .collect();
            let sizes: Vec<f64> = on_screen.iter().map(|b| b.w.max(b.h)).collect();
            let (lo, hi) = (
                sizes.iter().copied().fold(f64::INFINITY, f64::min),
                sizes.iter().copied().fold(0.0, f64::max),
            );
            assert!(hi / lo >= 8.0, "{name:?} {phase:?}: sizes {lo:.1}..{hi:.1}");
            let off = spec.frames - on_screen.len();
            assert!(off >= 10, "{name:?} {phase:?}: only {off} frames off-screen");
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
            assert!(
                median < 8.0,
                "{name:?} {phase:?}: median motion {median:.1} px/frame"
            );
            assert!(
                steps.iter().any(|&d| d > 30.0),
                "{name:?} {phase:?}: no hard jump"
            );
        }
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
/// occluders for at least 40 % of its frames (plan only: projected box at
/// least 30 % inside the frame and not within an overhead prop's cover).
/// The short person-finder test phase once had its whole 20 m walk covered.
#[test]
fn every_phase_has_its_target_present_often_enough() {
    for name in ScenarioName::ALL {
        for phase in Phase::ALL {
            let spec = ScenarioSpec {
                detail: 0.02,
                ..ScenarioSpec::new(name, phase, DEFAULT_SEED)
            };
            let s = Scenario::new(spec).expect("valid spec");
            let (plan, world) = (s.plan(), s.world());
            let present = (0..spec.frames)
                .filter(|&i| {
                    let on_screen = plan.projected_target(world, i, 720, 720).is_some_and(|b| {
                        b.clip(720.0, 720.0)
                            .is_some_and(|c| c.w * c.h >= MIN_VISIBLE * b.w * b.h)
                    });
                    let p = plan.target.poses[i].position;
                    let covered = world.props.iter().filter(|q| q.above).any(|q| {
                        let e = world.sprites[q.sprite].extent;
                        let cover = 0.35 * f64::from(e[0].min(e[1]));
                        (q.position[0] - p[0]).hypot(q.position[1] - p[1]) < cover
                    });
                    on_screen && !covered
                })
                .count();
            let share = present as f64 / spec.frames as f64;
            assert!(
                share >= 0.4,
                "{name:?} {phase:?}: target present in {present} of {} frames",
                spec.frames
            );
        }
    }
}
