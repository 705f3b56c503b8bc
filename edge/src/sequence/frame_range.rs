//! A range of a sequence's frames as the command line gives it: `A..B`,
//! 1-based and inclusive, or `A..` to the last frame.

use std::fmt;
use std::str::FromStr;

/// Frames `first..=last` of a sequence, 1-based; `last` `None` for the last
/// frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FrameRange {
    /// The first frame, 1-based.
    pub first: usize,
    /// The last frame, 1-based and included; `None` for the sequence's last.
    pub last: Option<usize>,
}

/// Why a frame range does not parse.
#[derive(Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0:?} is not a frame range: expected A..B (1-based, inclusive, A <= B) or A..")]
pub struct FrameRangeError(String);

impl FromStr for FrameRange {
    type Err = FrameRangeError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || FrameRangeError(s.to_string());
        let (first, last) = s.split_once("..").ok_or_else(bad)?;
        let first: usize = first.trim().parse().map_err(|_| bad())?;
        let last = match last.trim() {
            "" => None,
            last => Some(last.parse::<usize>().map_err(|_| bad())?),
        };
        if first == 0 || last.is_some_and(|last| last < first) {
            return Err(bad());
        }
        Ok(Self { first, last })
    }
}

impl fmt::Display for FrameRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.last {
            Some(last) => write!(f, "{}..{last}", self.first),
            None => write!(f, "{}..", self.first),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::FrameRange;

    #[test]
    fn ranges_parse_one_based_and_inclusive() {
        let r = |s: &str| s.parse::<FrameRange>();
        assert_eq!(
            r("3..10"),
            Ok(FrameRange {
                first: 3,
                last: Some(10)
            })
        );
        assert_eq!(
            r("5..5"),
            Ok(FrameRange {
                first: 5,
                last: Some(5)
            })
        );
        assert_eq!(r("7.."), Ok(FrameRange { first: 7, last: None }));
        for bad in ["0..4", "5..4", "3", "a..4", "3..b", "..4", ""] {
            let e = r(bad).unwrap_err().to_string();
            assert!(e.contains("A..B"), "{bad}: {e}");
        }
        assert_eq!(r("2..9").unwrap().to_string(), "2..9");
    }
}
