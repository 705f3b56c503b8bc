//! Parsing and formatting `groundtruth.txt` lines.

use super::SequenceError;
use crate::geometry::BBox;
use std::path::Path;

/// Parses a whole ground-truth file: one `x,y,w,h` line per frame, fields
/// separated by commas, tabs or spaces (mixed is fine). `NaN` in all four
/// fields, or `0,0,0,0`, means the target is absent (`None`). Trailing empty
/// lines are ignored; an empty line elsewhere is an error, as are
/// non-numeric fields, a field count other than four, a negative size, or a
/// partly-NaN line. `path` only names the file in errors.
pub fn parse_groundtruth(text: &str, path: &Path) -> Result<Vec<Option<BBox>>, SequenceError> {
    let lines: Vec<&str> = text.trim_end().lines().collect();
    let lines = if text.trim().is_empty() { Vec::new() } else { lines };
    lines
        .iter()
        .enumerate()
        .map(|(i, line)| {
            parse_line(line).map_err(|message| SequenceError::GroundTruth {
                path: path.to_path_buf(),
                line: i + 1,
                message,
            })
        })
        .collect()
}

fn parse_line(line: &str) -> Result<Option<BBox>, String> {
    let fields: Vec<&str> = line
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|f| !f.is_empty())
        .collect();
    if fields.len() != 4 {
        return Err(format!(
            "expected 4 fields x,y,w,h, found {} in {line:?}",
            fields.len()
        ));
    }
    let mut v = [0.0f64; 4];
    for (slot, field) in v.iter_mut().zip(&fields) {
        *slot = field
            .parse::<f64>()
            .map_err(|_| format!("field {field:?} is not a number"))?;
        if slot.is_infinite() {
            return Err(format!("field {field:?} is not finite"));
        }
    }
    let nans = v.iter().filter(|x| x.is_nan()).count();
    match nans {
        4 => return Ok(None),
        0 => {}
        _ => return Err(format!("some fields are NaN and some are not in {line:?}")),
    }
    if v == [0.0; 4] {
        return Ok(None);
    }
    let [x, y, w, h] = v;
    if w < 0.0 || h < 0.0 {
        return Err(format!("negative size {w}x{h}"));
    }
    if w == 0.0 || h == 0.0 {
        return Err(format!(
            "empty box {w}x{h} (write NaN,NaN,NaN,NaN for an absent target)"
        ));
    }
    Ok(Some(BBox::new(x, y, w, h)))
}

/// Formats one ground-truth line (no newline): `x,y,w,h` with two decimals,
/// or `NaN,NaN,NaN,NaN` for an absent target.
pub fn format_groundtruth_line(b: Option<&BBox>) -> String {
    match b {
        Some(b) => format!("{:.2},{:.2},{:.2},{:.2}", b.x, b.y, b.w, b.h),
        None => "NaN,NaN,NaN,NaN".to_string(),
    }
}

/// Parses a whole look-alikes file: one line per frame holding that frame's
/// look-alike boxes, each `x,y,w,h` as in the ground truth, separated by `;`;
/// an empty line for a frame without any. `path` only names the file in
/// errors.
pub fn parse_lookalikes(text: &str, path: &Path) -> Result<Vec<Vec<BBox>>, SequenceError> {
    text.lines()
        .enumerate()
        .map(|(i, line)| {
            line.split(';')
                .filter(|b| !b.trim().is_empty())
                .map(|b| match parse_line(b) {
                    Ok(Some(b)) => Ok(b),
                    Ok(None) => Err("an absent box among look-alikes (leave the line empty)".to_string()),
                    Err(message) => Err(message),
                })
                .collect::<Result<Vec<_>, _>>()
                .map_err(|message| SequenceError::GroundTruth {
                    path: path.to_path_buf(),
                    line: i + 1,
                    message,
                })
        })
        .collect()
}

/// Formats one look-alikes line (no newline): the boxes as ground-truth
/// boxes, separated by `;`.
pub fn format_lookalikes_line(boxes: &[BBox]) -> String {
    let boxes: Vec<String> = boxes.iter().map(|b| format_groundtruth_line(Some(b))).collect();
    boxes.join(";")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Vec<Option<BBox>>, SequenceError> {
        parse_groundtruth(text, Path::new("gt.txt"))
    }

    #[test]
    fn accepts_every_separator_and_absent_forms() {
        let gt =
            parse("1,2,3,4\n5\t6\t7\t8\n9 10  11 12\nNaN,NaN,NaN,NaN\n0,0,0,0\n1, 2,\t3 ,4\n\n").unwrap();
        assert_eq!(gt.len(), 6);
        assert_eq!(gt[0], Some(BBox::new(1.0, 2.0, 3.0, 4.0)));
        assert_eq!(gt[1], Some(BBox::new(5.0, 6.0, 7.0, 8.0)));
        assert_eq!(gt[2], Some(BBox::new(9.0, 10.0, 11.0, 12.0)));
        assert_eq!(gt[3], None);
        assert_eq!(gt[4], None);
        assert_eq!(gt[5], Some(BBox::new(1.0, 2.0, 3.0, 4.0)));
        assert_eq!(parse("nan\tnan\tnan\tnan").unwrap(), vec![None]);
    }

    fn error_of(text: &str) -> String {
        parse(text).unwrap_err().to_string()
    }

    #[test]
    fn refuses_bad_lines_naming_file_and_line() {
        assert!(error_of("1,2,3,4\n1,2,x,4").starts_with("gt.txt:2: field \"x\""));
        assert!(error_of("1,2,3").contains("gt.txt:1: expected 4 fields"));
        assert!(error_of("1,2,3,4,5").contains("expected 4 fields"));
        assert!(error_of("1,2,-3,4").contains("gt.txt:1: negative size"));
        assert!(error_of("1,2,3,4\n\n1,2,3,4").contains("gt.txt:2: expected 4 fields"));
        assert!(error_of("NaN,2,3,4").contains("some fields are NaN"));
        assert!(error_of("1,2,0,4").contains("empty box"));
        assert!(error_of("1,2,inf,4").contains("not finite"));
    }

    #[test]
    fn format_round_trips() {
        let b = BBox::new(1.25, 2.5, 30.0, 40.75);
        let line = format_groundtruth_line(Some(&b));
        assert_eq!(parse(&line).unwrap(), vec![Some(b)]);
        assert_eq!(parse(&format_groundtruth_line(None)).unwrap(), vec![None]);
    }

    #[test]
    fn lookalikes_round_trip_and_refuse_bad_boxes() {
        let (a, b) = (BBox::new(1.0, 2.0, 3.0, 4.0), BBox::new(5.5, 6.0, 7.0, 8.25));
        let text = [vec![a, b], vec![], vec![b]]
            .iter()
            .map(|boxes| format_lookalikes_line(boxes) + "\n")
            .collect::<String>();
        let path = Path::new("lookalikes.txt");
        assert_eq!(
            parse_lookalikes(&text, path).unwrap(),
            vec![vec![a, b], vec![], vec![b]]
        );
        let error = |text| parse_lookalikes(text, path).unwrap_err().to_string();
        assert!(error("1,2,3,4\n1,2,3").starts_with("lookalikes.txt:2: expected 4 fields"));
        assert!(error("NaN,NaN,NaN,NaN").contains("an absent box"));
    }
}
