//! Value parsers shared by subcommands' arguments, so that a flag two
//! commands take is refused with the same words by both.

/// A number in `[0, 1)`; `meaning` says in the error what it is.
fn unit_fraction(s: &str, meaning: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if (0.0..1.0).contains(&x) => Ok(x),
        Ok(x) => Err(format!("{x} is outside [0, 1): {meaning}")),
        Err(e) => Err(e.to_string()),
    }
}

/// A `--average` decay: a number in `[0, 1)`.
pub(super) fn average_decay(s: &str) -> Result<f64, String> {
    unit_fraction(s, "the average keeps this share of itself per round")
}

/// A `--light-jitter` amplitude: a number in `[0, 1)`.
pub(super) fn light_jitter(s: &str) -> Result<f32, String> {
    unit_fraction(s, "the red and blue gains are drawn from 1 +- this").map(|a| a as f32)
}

/// A `--label-check` answer to a disagreeing label: `tracked` or `skip`.
pub(super) fn disagreement(s: &str) -> Result<clickbait_edge::engine::Disagreement, String> {
    use clickbait_edge::engine::Disagreement;
    match s {
        "tracked" => Ok(Disagreement::Tracked),
        "skip" => Ok(Disagreement::Skip),
        _ => Err(format!(
            "{s:?}: give tracked (train on the tracked box) or skip (no round)"
        )),
    }
}

/// A detection score threshold: a number in `[0, 1]`.
pub(super) fn score(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if (0.0..=1.0).contains(&x) => Ok(x),
        Ok(x) => Err(format!("{x} is outside [0, 1]: scores are probabilities")),
        Err(e) => Err(e.to_string()),
    }
}

/// A box `X,Y,W,H` in pixels, with a positive width and height.
pub(super) fn bbox(s: &str) -> Result<clickbait_edge::geometry::BBox, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().map_err(|e| format!("{p:?}: {e}")))
        .collect::<Result<_, _>>()?;
    match v[..] {
        [x, y, w, h] if [x, y, w, h].iter().all(|c| c.is_finite()) && w > 0.0 && h > 0.0 => {
            Ok(clickbait_edge::geometry::BBox::new(x, y, w, h))
        }
        _ => Err(format!("{s:?}: expected X,Y,W,H in pixels with W and H above 0")),
    }
}

#[cfg(test)]
mod tests {
    use super::{average_decay, bbox, light_jitter, score};

    #[test]
    fn scores_and_boxes_are_checked() {
        assert_eq!(score("0.3"), Ok(0.3));
        assert_eq!(score("1"), Ok(1.0));
        assert!(score("1.5").unwrap_err().contains("[0, 1]"));
        let b = bbox("10, 20,30,40").unwrap();
        assert_eq!((b.x, b.y, b.w, b.h), (10.0, 20.0, 30.0, 40.0));
        for bad in ["1,2,3", "1,2,0,4", "1,2,3,x", "1,2,3,4,5", "1,2,NaN,4"] {
            assert!(bbox(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn fractions_outside_zero_to_one_are_refused_with_their_meaning() {
        assert_eq!(light_jitter("0.2"), Ok(0.2));
        assert_eq!(average_decay("0"), Ok(0.0));
        for bad in ["1", "-0.1", "1.5"] {
            let e = light_jitter(bad).unwrap_err();
            assert!(e.contains("outside [0, 1)") && e.contains("red and blue"), "{e}");
            assert!(average_decay(bad).unwrap_err().contains("share of itself"));
        }
        assert!(light_jitter("a fifth").is_err());
    }
}
