//! Strategies compared on a scenario as in the paper's Table I: `P_f` is
//! the lowest `P_max` among the paper's strategies, so every one of them
//! reaches it, and each strategy is summarised up to it (clicks to `P_f`,
//! mean ITB). Our strategies are held to the paper's `P_f`: one that never
//! reaches it shows no clicks to `P_f`.

use super::run::Summary;
use super::{Strategy, Timeline, TootError};
use serde::Serialize;
use std::fmt::Write as _;

/// One scenario's comparison.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Comparison {
    /// The scenario's name.
    pub scenario: String,
    /// The common final performance: the lowest `P_max` of the paper's
    /// strategies (of all when none of them ran).
    pub p_f: f64,
    /// Each strategy summarised up to `p_f`, in the order given.
    pub strategies: Vec<Summary>,
    /// The share of the test phase's targets a default box of the detector
    /// fits at the matching IoU ([`crate::detect::encoding::coverage`]).
    pub test_coverage: Option<f64>,
}

/// Compares the `(strategy, runs, mean timeline)` results of `scenario`,
/// whose test targets a default box fits in the share `test_coverage`.
pub fn compare(
    scenario: &str,
    test_coverage: Option<f64>,
    results: &[(Strategy, usize, &Timeline)],
) -> Result<Comparison, TootError> {
    if results.is_empty() {
        return Err(TootError::Invalid(format!("{scenario}: no strategy to compare")));
    }
    let any_paper = results.iter().any(|r| r.0.in_paper());
    let mut p_f = f64::INFINITY;
    for &(strategy, runs, mean) in results {
        if strategy.in_paper() || !any_paper {
            p_f = p_f.min(Summary::of(strategy, runs, None, mean)?.p_max);
        }
    }
    let strategies = results
        .iter()
        .map(|&(strategy, runs, mean)| Summary::of(strategy, runs, Some(p_f), mean))
        .collect::<Result<_, _>>()?;
    Ok(Comparison {
        scenario: scenario.to_string(),
        p_f,
        strategies,
        test_coverage,
    })
}

/// The comparisons as a Markdown table, one row per scenario and strategy.
pub fn markdown(comparisons: &[Comparison]) -> String {
    let mut text = String::from(
        "| scenario | strategy | runs | P_0 | P_max | P_f | rounds | clicks | clicks to P_f | mean ITB to P_f | re-acquired, skipped |\n\
         |---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    let or_dash = |v: Option<String>| v.unwrap_or_else(|| "-".into());
    for c in comparisons {
        for s in &c.strategies {
            writeln!(
                text,
                "| {} | {} | {} | {:.3} | {:.3} | {:.3} | {} | {} | {} | {} | {:.0}, {:.0} |",
                c.scenario,
                s.strategy.name(),
                s.runs,
                s.p0,
                s.p_max,
                c.p_f,
                s.rounds,
                s.clicks_total,
                or_dash(s.clicks_to_p_f.map(|n| n.to_string())),
                or_dash(s.mean_itb.map(|m| format!("{m:.2e}"))),
                s.engine.reacquired,
                s.engine.skipped,
            )
            .expect("writing to a String");
        }
    }
    let covered: Vec<String> = comparisons
        .iter()
        .filter_map(|c| Some(format!("{} {:.0} %", c.scenario, 100.0 * c.test_coverage?)))
        .collect();
    if !covered.is_empty() {
        writeln!(
            text,
            "\nTest targets a default box fits at IoU 0.5 (SSD's matching threshold; an upper bound on the recall training readily reaches): {}.",
            covered.join(", ")
        )
        .expect("writing to a String");
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::toot::Row;

    fn row(round: usize, frame: usize, u: bool, p: Option<f64>) -> Row {
        Row {
            round,
            frame,
            u,
            trained: frame > 0,
            p,
        }
    }

    #[test]
    fn p_f_is_the_lowest_p_max_and_every_strategy_reaches_it() {
        // bbox: a click each round, up to 0.6; track: one click, up to 0.5.
        let bbox = vec![
            row(0, 0, false, Some(0.1)),
            row(1, 1, true, Some(0.3)),
            row(2, 2, true, Some(0.6)),
        ];
        let track = vec![
            row(0, 0, false, Some(0.1)),
            row(1, 1, true, Some(0.5)),
            row(2, 2, false, Some(0.4)),
        ];
        let c = compare(
            "toy",
            Some(0.25),
            &[(Strategy::Bbox, 5, &bbox), (Strategy::Track, 5, &track)],
        )
        .unwrap();
        assert_eq!(c.p_f, 0.5);
        let (b, t) = (&c.strategies[0], &c.strategies[1]);
        assert_eq!((b.clicks_to_p_f, t.clicks_to_p_f), (Some(2), Some(1)));
        assert!((b.mean_itb.unwrap() - 0.25).abs() < 1e-12);
        assert!((t.mean_itb.unwrap() - 0.4).abs() < 1e-12);

        let table = markdown(&[c]);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(lines.len(), 6);
        assert!(lines[0].starts_with("| scenario | strategy |"));
        assert_eq!(
            lines[3],
            "| toy | track | 5 | 0.100 | 0.500 | 0.500 | 2 | 1 | 1 | 4.00e-1 | 0, 0 |"
        );
        assert!(lines[5].ends_with(": toy 25 %."), "{}", lines[5]);
        assert!(compare("none", None, &[]).is_err());
    }

    #[test]
    fn our_strategies_are_held_to_the_papers_p_f() {
        let bbox = vec![row(0, 0, false, Some(0.1)), row(1, 1, true, Some(0.6))];
        let ours = vec![row(0, 0, false, Some(0.1)), row(1, 1, true, Some(0.4))];
        let results = [(Strategy::Bbox, 1, &bbox), (Strategy::TrackSelect, 1, &ours)];
        let c = compare("toy", None, &results).unwrap();
        assert_eq!(c.p_f, 0.6, "track+select's lower P_max does not lower P_f");
        assert_eq!(c.strategies[1].clicks_to_p_f, None);
        // Alone, ours set P_f.
        let c = compare("toy", None, &results[1..]).unwrap();
        assert_eq!(c.p_f, 0.4);
    }
}
