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

#[cfg(test)]
mod tests {
    use super::{average_decay, light_jitter};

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
