//! Median Flow's tests on synthetic frames.

use super::stats::median;
use super::*;
use crate::track::lucas_kanade::LucasKanadeParams;
use crate::track::test_frames::{patch_by_edge, textured, textured_disc};
use image::Rgb;

const W: u32 = 200;
const H: u32 = 150;

fn start(params: MedianFlowParams, target: BBox) -> MedianFlow {
    let mut tracker = MedianFlow::new(params);
    tracker.init(&textured(W, H, 0.0, 0.0, 1.0), target).unwrap();
    tracker
}

#[test]
fn search_spans_are_widened_to_what_the_pyramid_needs() {
    // Wide enough: unchanged, whole pixels.
    assert_eq!(span(10.4, 200.2, 100, 720), (10, 191));
    // Cut by the frame's top edge and too short: widened downwards.
    assert_eq!(span(-80.0, 141.0, 176, 720), (0, 176));
    // Too short in the middle: widened on both sides.
    assert_eq!(span(300.0, 340.0, 100, 720), (270, 100));
    // At the far edge: moved inside; never more than the frame.
    assert_eq!(span(700.0, 800.0, 100, 720), (620, 100));
    assert_eq!(span(10.0, 20.0, 1000, 720), (0, 720));
}

#[test]
fn follows_a_translation() {
    let target = BBox::new(70.0, 50.0, 40.0, 30.0);
    let mut tracker = start(MedianFlowParams::default(), target);
    for step in 1..=4 {
        let (dx, dy) = (2.5 * step as f64, -1.5 * step as f64);
        let got = tracker.update(&textured(W, H, dx, dy, 1.0)).unwrap();
        let want = BBox::new(target.x + dx, target.y + dy, target.w, target.h);
        assert!(got.is_close(&want, 0.3), "step {step}: {got:?} vs {want:?}");
    }
}

#[test]
fn drift_correction_moves_a_box_back_onto_its_template() {
    // A box one template cell off the target on an unchanged frame comes
    // back; with the correction off, or against a flat frame, it stays.
    let target = BBox::new(60.0, 40.0, 48.0, 32.0);
    let frame = textured(W, H, 0.0, 0.0, 1.0);
    let cell = (target.w / TEMPLATE_SIDE as f64, target.h / TEMPLATE_SIDE as f64);
    let drifted = BBox::new(target.x + cell.0, target.y - cell.1, target.w, target.h);
    let corrected = |params: MedianFlowParams, next: &RgbImage| {
        let mut tracker = start(params, target);
        let region = tracker.search_region(next, &drifted);
        tracker
            .next
            .build(next, region, params.flow.levels, params.flow.min_level_side());
        tracker.reanchor(drifted)
    };
    let on = MedianFlowParams::default();
    assert!(corrected(on, &frame).is_close(&target, 1e-6));
    let off = MedianFlowParams { reanchor: None, ..on };
    assert_eq!(corrected(off, &frame), drifted);
    let flat = RgbImage::from_pixel(W, H, Rgb([128; 3]));
    assert_eq!(corrected(on, &flat), drifted);
}

#[test]
fn the_template_takes_its_share_of_each_new_look() {
    // Blending a flat grey look into the start template moves each
    // sample that share of the way to grey; without updates it stays.
    let target = BBox::new(60.0, 40.0, 48.0, 32.0);
    let flat = RgbImage::from_pixel(W, H, Rgb([128; 3]));
    let blended = |template_update| {
        let params = MedianFlowParams {
            template_update,
            ..MedianFlowParams::default()
        };
        let mut tracker = start(params, target);
        let start_template = tracker.template.clone();
        let region = tracker.search_region(&flat, &target);
        tracker
            .next
            .build(&flat, region, params.flow.levels, params.flow.min_level_side());
        tracker.update_template(&target);
        (start_template, tracker.template)
    };
    let (start_template, half) = blended(Some(0.5));
    assert!(start_template.iter().any(|&t| (t - 128.0).abs() > 10.0));
    for (t, h) in start_template.iter().zip(&half) {
        assert!((h - (t + 128.0) / 2.0).abs() < 1e-3, "{t} -> {h}");
    }
    let (start_template, kept) = blended(None);
    assert_eq!(kept, start_template);
}

#[test]
fn follows_a_scale_change() {
    let target = BBox::from_center(100.0, 75.0, 50.0, 40.0);
    let mut tracker = start(MedianFlowParams::default(), target);
    let got = tracker.update(&textured(W, H, 0.0, 0.0, 1.1)).unwrap();
    let want = BBox::from_center(100.0, 75.0, 55.0, 44.0);
    assert!(
        (got.w - want.w).abs() < 0.25 && (got.h - want.h).abs() < 0.25,
        "{got:?} vs {want:?}"
    );
    // Under a zoom the points' shifts spread over +-2.2 px here; the
    // median of those the filters keep may sit a fraction of that off.
    let ((x, y), (wx, wy)) = (got.center(), want.center());
    assert!((x - wx).hypot(y - wy) < 1.0, "{got:?} vs {want:?}");
}

#[test]
fn a_zoom_beyond_the_limit_is_a_failure() {
    let target = BBox::from_center(100.0, 75.0, 50.0, 40.0);
    let params = MedianFlowParams {
        max_zoom: Some(1.05),
        redetect: None,
        ..MedianFlowParams::default()
    };
    let mut tracker = start(params, target);
    match tracker.update(&textured(W, H, 0.0, 0.0, 1.1)) {
        Err(TrackFailure::Zoom { ratio }) => assert!((ratio - 1.1).abs() < 0.02, "{ratio}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn anchors_keep_a_small_target_s_scale() {
    // A 20 px textured disc on a flat background grows by 6%: the outer
    // grid points' windows see only the disc's inside.
    let target = BBox::from_center(100.0, 75.0, 20.0, 20.0);
    let scale_error = |anchored_scale| {
        let mut tracker = MedianFlow::new(MedianFlowParams {
            anchored_scale,
            flow: LucasKanadeParams {
                // The wide window everywhere: its flows lean furthest.
                finest_window_radius: None,
                ..MedianFlowParams::default().flow
            },
            ..MedianFlowParams::default()
        });
        tracker.init(&textured_disc(W, H, 10.0, 1.0), target).unwrap();
        let got = tracker.update(&textured_disc(W, H, 10.0, 1.06)).unwrap();
        (got.w / target.w / 1.06 - 1.0).abs()
    };
    let (anchored, grid) = (scale_error(true), scale_error(false));
    assert!(
        anchored < 0.015 && anchored < grid / 2.0,
        "anchored {anchored}, grid {grid}"
    );
}

#[test]
fn fails_on_a_blank_frame_and_keeps_the_last_good_state() {
    let target = BBox::new(70.0, 50.0, 40.0, 30.0);
    let mut tracker = start(MedianFlowParams::default(), target);
    let blank = RgbImage::from_pixel(W, H, Rgb([128; 3]));
    // Flow into a flat frame goes nowhere coherent.
    let failure = tracker.update(&blank);
    assert!(
        matches!(
            failure,
            Err(TrackFailure::Residual { .. } | TrackFailure::NoPoints | TrackFailure::Zoom { .. })
        ),
        "{failure:?}"
    );
    let got = tracker.update(&textured(W, H, 1.0, 0.0, 1.0)).unwrap();
    assert!(got.is_close(&BBox::new(71.0, 50.0, 40.0, 30.0), 0.3), "{got:?}");
}

#[test]
fn fails_on_a_jump_to_unrelated_content() {
    let target = BBox::new(70.0, 50.0, 40.0, 30.0);
    let mut tracker = start(MedianFlowParams::default(), target);
    // The same texture, scrambled: every point finds some match, none agree.
    let jumped = textured(W, H, 0.0, 0.0, 1.0);
    let jumped = RgbImage::from_fn(W, H, |x, y| {
        *jumped.get_pixel((x * 7 + y * 13) % W, (y * 11 + x * 3) % H)
    });
    assert!(matches!(
        tracker.update(&jumped),
        Err(TrackFailure::Residual { .. }
            | TrackFailure::NoPoints
            | TrackFailure::LeftFrame
            | TrackFailure::Zoom { .. })
    ));
}

#[test]
fn the_fallback_search_follows_a_jump_beyond_the_usual_reach() {
    // One level reaches a few pixels; a jump of 24-28 px scatters its
    // points (a failure, here a zoom beyond a tight limit), and the
    // four-level second search follows.
    let target = BBox::new(70.0, 50.0, 40.0, 30.0);
    let mut params = MedianFlowParams {
        fallback_levels: None,
        max_zoom: Some(1.2),
        redetect: None,
        ..MedianFlowParams::default()
    };
    params.flow.levels = 1;
    for dx in [24.0, 28.0] {
        let jumped = textured(W, H, dx, -dx / 2.0, 1.0);
        let failure = start(params, target).update(&jumped);
        assert!(failure.is_err(), "{dx}: {failure:?}");
        let with_fallback = MedianFlowParams {
            fallback_levels: Some(4),
            ..params
        };
        let got = start(with_fallback, target).update(&jumped).unwrap();
        let want = BBox::new(target.x + dx, target.y - dx / 2.0, target.w, target.h);
        assert!(got.is_close(&want, 0.3), "{dx}: {got:?} vs {want:?}");
    }
}

#[test]
fn a_sparse_step_waits_for_the_fallback_search() {
    // A textured patch on flat tones jumps 40 px: one level's windows
    // find 47 of the 100 points, on the wrong places (the box lands
    // 23 px off). Asking for half the points, that step waits for the
    // two-level search, which follows the jump; with no fallback it is
    // still taken rather than failing.
    let patch = [100.0, 60.0, 30.0, 20.0];
    let target = BBox::new(patch[0], patch[1], patch[2], patch[3]);
    let k = 40.0;
    let want = BBox::new(target.x - k, target.y + k / 2.0, target.w, target.h);
    let run = |min_found, fallback_levels| {
        let mut params = MedianFlowParams {
            fallback_levels,
            fallback_window_radius: None,
            redetect: None,
            min_found,
            ..MedianFlowParams::default()
        };
        params.flow.levels = 1;
        let mut tracker = MedianFlow::new(params);
        let frame = |dx, dy| patch_by_edge(W, H, patch, 150.0, dx, dy);
        tracker.init(&frame(0.0, 0.0), target).unwrap();
        tracker.update(&frame(-k, k / 2.0)).unwrap()
    };
    let sparse = run(None, Some(2));
    assert!(!sparse.is_close(&want, 10.0), "{sparse:?}");
    let waited = run(Some(0.5), Some(2));
    assert!(waited.is_close(&want, 0.5), "{waited:?} vs {want:?}");
    assert_eq!(run(Some(0.5), None), run(None, None));
}

#[test]
fn a_lost_step_is_redetected_by_the_template() {
    // One level without fallbacks cannot follow a jump of 12 px: the
    // step fails, and the template's best match within half a box side
    // is the jumped box (6 and 4 of its 2 px cells away).
    let target = BBox::new(70.0, 50.0, 32.0, 32.0);
    let mut params = MedianFlowParams {
        fallback_levels: None,
        fallback_window_radius: None,
        max_zoom: Some(1.2),
        redetect: None,
        ..MedianFlowParams::default()
    };
    params.flow.levels = 1;
    let jumped = textured(W, H, 12.0, -8.0, 1.0);
    let lost = start(params, target).update(&jumped);
    assert!(lost.as_ref().is_err_and(TrackFailure::is_flow), "{lost:?}");
    let redetecting = MedianFlowParams {
        redetect: Some(REDETECT_MIN_NCC),
        ..params
    };
    let got = start(redetecting, target).update(&jumped).unwrap();
    let want = BBox::new(target.x + 12.0, target.y - 8.0, target.w, target.h);
    assert!(got.is_close(&want, 0.01), "{got:?} vs {want:?}");
    // A blank frame matches nothing.
    let blank = RgbImage::from_pixel(W, H, image::Rgb([90, 90, 90]));
    assert!(start(redetecting, target).update(&blank).is_err());
}

#[test]
fn narrow_windows_follow_a_jump_the_wide_ones_lose() {
    // A textured target at the frame's right edge, on a scene of two
    // flat tones, and the camera jumps: the 9x9 windows' searches
    // scatter (a zoom or residual failure on five and six levels), the 3x3 windows
    // find the jump.
    let patch = [170.0, 60.0, 30.0, 14.0];
    let target = BBox::new(patch[0], patch[1], patch[2], patch[3]);
    let wide_only = MedianFlowParams {
        fallback_window_radius: None,
        redetect: None,
        ..MedianFlowParams::default()
    };
    for k in [10.0, 40.0] {
        let run = |params| {
            let mut tracker = MedianFlow::new(params);
            tracker
                .init(&patch_by_edge(W, H, patch, 230.0, 0.0, 0.0), target)
                .unwrap();
            tracker.update(&patch_by_edge(W, H, patch, 230.0, -k, k / 2.0))
        };
        let lost = run(wide_only);
        assert!(lost.as_ref().is_err_and(TrackFailure::is_flow), "{k}: {lost:?}");
        let got = run(MedianFlowParams::default()).unwrap();
        let want = BBox::new(target.x - k, target.y + k / 2.0, target.w, target.h);
        assert!(got.is_close(&want, 1.0), "{k}: {got:?} vs {want:?}");
    }
}

#[test]
fn residual_threshold_decides_failure() {
    // A 1.25x zoom about the box's centre moves each point away from the
    // median (nearly zero) shift by a quarter of its distance from the
    // centre: a median residual of a few pixels, above a 2 px threshold
    // and below a 30 px one.
    let target = BBox::from_center(W as f64 / 2.0, H as f64 / 2.0, 80.0, 60.0);
    let zoomed = textured(W, H, 0.0, 0.0, 1.25);
    let with_limit = |max_residual| MedianFlowParams {
        max_residual,
        ..MedianFlowParams::opencv()
    };
    let strict = start(with_limit(2.0), target).update(&zoomed);
    assert!(
        matches!(strict, Err(TrackFailure::Residual { median_px }) if median_px > 2.0),
        "{strict:?}"
    );
    assert!(start(with_limit(30.0), target).update(&zoomed).is_ok());
}

#[test]
fn box_checks_refuse_degenerate_and_outside_boxes() {
    let mut tracker = MedianFlow::new(MedianFlowParams::default());
    let frame = textured(W, H, 0.0, 0.0, 1.0);
    assert_eq!(
        tracker.init(&frame, BBox::new(10.0, 10.0, 1.0, 30.0)),
        Err(TrackFailure::Degenerate)
    );
    assert_eq!(
        tracker.init(&frame, BBox::new(190.0, 10.0, 40.0, 30.0)),
        Err(TrackFailure::LeftFrame)
    );
    assert_eq!(tracker.update(&frame), Err(TrackFailure::NotInitialised));
    tracker.init(&frame, BBox::new(10.0, 10.0, 40.0, 30.0)).unwrap();
    assert!(matches!(
        tracker.update(&RgbImage::new(10, 10)),
        Err(TrackFailure::FrameSize { .. })
    ));
}

#[test]
fn forward_backward_predictor_fails_before_the_vote() {
    let target = BBox::new(70.0, 50.0, 40.0, 30.0);
    let params = MedianFlowParams {
        max_fb_median: Some(0.5),
        ..MedianFlowParams::default()
    };
    assert!(start(params, target)
        .update(&textured(W, H, 2.0, 1.0, 1.0))
        .is_ok());
    let frame = textured(W, H, 0.0, 0.0, 1.0);
    let scrambled = RgbImage::from_fn(W, H, |x, y| {
        *frame.get_pixel((x * 7 + y * 13) % W, (y * 11 + x * 3) % H)
    });
    let failure = start(params, target).update(&scrambled);
    assert!(
        matches!(failure, Err(TrackFailure::Unreliable { fb_median }) if fb_median > 0.5),
        "{failure:?}"
    );
}

#[test]
fn a_search_region_tracks_like_the_whole_frame() {
    let (w, h) = (400, 300);
    let target = BBox::new(150.0, 120.0, 24.0, 20.0);
    let regional = MedianFlowParams {
        search_margin: Some(0.5),
        ..MedianFlowParams::default()
    };
    let frames: Vec<_> = (0..3)
        .map(|k| textured(w, h, 3.0 * k as f64, 2.0 * k as f64, 1.0))
        .collect();
    let whole = MedianFlowParams {
        search_margin: None,
        ..regional
    };
    let boxes: Vec<_> = [whole, regional]
        .into_iter()
        .map(|params| {
            let mut tracker = MedianFlow::new(params);
            tracker.init(&frames[0], target).unwrap();
            [
                tracker.update(&frames[1]).unwrap(),
                tracker.update(&frames[2]).unwrap(),
            ]
        })
        .collect();
    assert!(
        boxes[1].iter().zip(&boxes[0]).all(|(a, b)| a.is_close(b, 0.05)),
        "{boxes:?}"
    );
    assert!(
        boxes[1][1].is_close(&BBox::new(156.0, 124.0, 24.0, 20.0), 0.3),
        "{boxes:?}"
    );
}

#[test]
fn the_thread_count_does_not_change_the_result() {
    // A zoom and a shift, then a frame the points cannot follow: the same
    // boxes and failure from one thread as from three.
    let target = BBox::new(60.0, 40.0, 50.0, 40.0);
    let frames = [
        textured(W, H, 2.0, -1.0, 1.05),
        textured(W, H, 4.5, -2.0, 1.1),
        RgbImage::from_pixel(W, H, Rgb([128; 3])),
    ];
    let run = |threads| {
        let mut tracker = MedianFlow::with_threads(MedianFlowParams::default(), threads);
        assert_eq!(tracker.threads(), threads);
        tracker.init(&textured(W, H, 0.0, 0.0, 1.0), target).unwrap();
        frames.iter().map(|f| tracker.update(f)).collect::<Vec<_>>()
    };
    let one = run(1);
    assert!(one[0].is_ok() && one[1].is_ok() && one[2].is_err(), "{one:?}");
    assert_eq!(run(3), one);
}

#[test]
fn points_flow_did_not_find_take_no_part_in_the_filters() {
    // Three found points and two unfound ones with a perfect score: the
    // medians are the found points' (FB 0.5, NCC 0.8), so the unfound
    // ones would otherwise pull the FB median down to 0.1.
    let point = |found_forward, fb_error, ncc| Tracked {
        found_forward,
        fb_error,
        ncc,
        ..Tracked::default()
    };
    let points = [
        point(true, 0.1, 0.9),
        point(false, 0.0, 1.0),
        point(true, 0.5, 0.8),
        point(false, 0.0, 1.0),
        point(true, 0.9, 0.7),
    ];
    let (mut values, mut kept) = (Vec::new(), Vec::new());
    assert_eq!(keep_consistent(&points, &mut values, &mut kept), 0.5);
    assert_eq!(kept, [0, 2]);
    let unfound = [point(false, 0.0, 1.0)];
    assert!(keep_consistent(&unfound, &mut values, &mut kept).is_nan());
    assert!(kept.is_empty());
}

#[test]
fn median_averages_the_middle_pair() {
    assert_eq!(median(&mut [3.0, 1.0, 2.0]), 2.0);
    assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
}
