//! CSV loading for the data files (drive cycles, engine and motor maps, curves): a text or a
//! file read through the `csv` crate into a header row and data rows of trimmed fields, each
//! with its 1-based line number, and numbers taken from it with errors that name the file, the
//! row (line number), the column and the value.
//!
//! Rules: lines that are blank or whose first non-blank character is `#` are comments and are
//! skipped; the first other line is the header; fields are separated by `,`, trimmed of
//! whitespace, and quotes have no special meaning (a field never spans lines); rows may have
//! any number of fields (each loader says how many it needs, see [`CsvError::FieldCount`]).
//! A number is what `str::parse::<f64>` accepts, so `NaN` and `inf` parse and
//! [`CsvText::finite`] rejects them where only finite numbers make sense.
//!
//! Files from spreadsheets and other tools: a UTF-8 byte-order mark at the start is skipped,
//! and lines may end in CRLF. A header that names a column twice is refused
//! ([`CsvError::DuplicateColumn`]); a data row with more fields than the header is refused by
//! the loaders that need one field per column ([`CsvError::ExtraField`]).

use std::path::Path;

/// Why a CSV text cannot be used. Every variant names the file; where it applies, the row
/// (1-based line number in the file), the column and the value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CsvError {
    /// The file cannot be read.
    #[error("{file}: cannot read: {message}")]
    Io {
        /// File name.
        file: String,
        /// OS message.
        message: String,
    },
    /// The CSV reader refused the text.
    #[error("{file}: row {row}: {message}")]
    Syntax {
        /// File name.
        file: String,
        /// 1-based line number.
        row: usize,
        /// Reader message.
        message: String,
    },
    /// Only comments and blank lines.
    #[error("{file}: no header row")]
    NoHeader {
        /// File name.
        file: String,
    },
    /// The header lacks a column.
    #[error("{file}: row {row} (header) has no column `{column}`; found: {found}")]
    MissingColumn {
        /// File name.
        file: String,
        /// 1-based line number of the header.
        row: usize,
        /// Column wanted.
        column: String,
        /// The header as found.
        found: String,
    },
    /// A row has another number of fields than the loader needs.
    #[error("{file}: row {row}: {found} fields, the header has {expected}")]
    FieldCount {
        /// File name.
        file: String,
        /// 1-based line number.
        row: usize,
        /// Fields found.
        found: usize,
        /// Fields needed (those of the header).
        expected: usize,
    },
    /// The header names a column twice.
    #[error("{file}: row {row} (header): column `{column}` appears twice (columns {first} and {second}); each column name must be unique")]
    DuplicateColumn {
        /// File name.
        file: String,
        /// 1-based line number of the header.
        row: usize,
        /// The repeated name.
        column: String,
        /// 1-based position of its first appearance.
        first: usize,
        /// 1-based position of its second appearance.
        second: usize,
    },
    /// A data row has more fields than the header has columns.
    #[error("{file}: row {row}, column {column}: extra field `{value}`; the header has {expected} columns")]
    ExtraField {
        /// File name.
        file: String,
        /// 1-based line number.
        row: usize,
        /// 1-based position of the first field past the header.
        column: usize,
        /// Its text.
        value: String,
        /// Columns in the header.
        expected: usize,
    },
    /// A field is not a number.
    #[error("{file}: row {row}, column `{column}`: `{value}` is not a number")]
    NotANumber {
        /// File name.
        file: String,
        /// 1-based line number.
        row: usize,
        /// Column name (the header's field, or its 1-based position where the header has none).
        column: String,
        /// Text found.
        value: String,
    },
    /// A field is NaN or infinite where a finite number is needed.
    #[error("{file}: row {row}, column `{column}`: `{value}` is not a finite number")]
    NonFinite {
        /// File name.
        file: String,
        /// 1-based line number.
        row: usize,
        /// Column name.
        column: String,
        /// Text found.
        value: String,
    },
}

/// One line of a CSV text: its 1-based line number and its trimmed fields.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    line: usize,
    fields: Vec<String>,
}

impl Row {
    /// 1-based line number in the file.
    pub fn line(&self) -> usize {
        self.line
    }

    /// The trimmed fields.
    pub fn fields(&self) -> &[String] {
        &self.fields
    }

    /// Field `i` (0-based), `""` past the end.
    pub fn get(&self, i: usize) -> &str {
        self.fields.get(i).map_or("", String::as_str)
    }

    /// Number of fields.
    pub fn len(&self) -> usize {
        self.fields.len()
    }

    /// True for a row without fields (never produced by the loader).
    pub fn is_empty(&self) -> bool {
        self.fields.is_empty()
    }

    /// The fields joined with `,`, as the line reads without its spaces.
    pub fn joined(&self) -> String {
        self.fields.join(",")
    }
}

/// A parsed CSV text: the header row and the data rows, named by `file` in every error.
#[derive(Debug, Clone, PartialEq)]
pub struct CsvText {
    file: String,
    header: Row,
    rows: Vec<Row>,
}

impl CsvText {
    /// Reads and parses a file; errors name the path as displayed.
    pub fn read(path: &Path) -> Result<Self, CsvError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| CsvError::Io {
            file: file.clone(),
            message: e.to_string(),
        })?;
        Self::parse(&text, &file)
    }

    /// Parses `text`; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, CsvError> {
        let mut lines = rows(text, file);
        let header = lines.next().ok_or_else(|| CsvError::NoHeader {
            file: file.to_string(),
        })??;
        let names = header.fields();
        for (j, name) in names.iter().enumerate() {
            if name.is_empty() {
                continue;
            }
            if let Some(i) = names[..j].iter().position(|n| n == name) {
                return Err(CsvError::DuplicateColumn {
                    file: file.to_string(),
                    row: header.line,
                    column: name.clone(),
                    first: i + 1,
                    second: j + 1,
                });
            }
        }
        Ok(Self {
            file: file.to_string(),
            header,
            rows: lines.collect::<Result<_, _>>()?,
        })
    }

    /// The file name given at parse time.
    pub fn file(&self) -> &str {
        &self.file
    }

    /// The header row.
    pub fn header(&self) -> &Row {
        &self.header
    }

    /// The data rows after the header, in file order.
    pub fn rows(&self) -> &[Row] {
        &self.rows
    }

    /// Index of the header column `name`.
    pub fn column(&self, name: &str) -> Result<usize, CsvError> {
        self.header
            .fields
            .iter()
            .position(|c| c == name)
            .ok_or_else(|| CsvError::MissingColumn {
                file: self.file.clone(),
                row: self.header.line,
                column: name.to_string(),
                found: self.header.joined(),
            })
    }

    fn column_name(&self, col: usize) -> String {
        match self.header.fields.get(col) {
            Some(name) if !name.is_empty() => name.clone(),
            _ => (col + 1).to_string(),
        }
    }

    /// Field `col` of `row` as a number (`str::parse::<f64>`: NaN and infinities pass).
    pub fn number(&self, row: &Row, col: usize) -> Result<f64, CsvError> {
        let s = row.get(col);
        s.parse::<f64>().map_err(|_| CsvError::NotANumber {
            file: self.file.clone(),
            row: row.line,
            column: self.column_name(col),
            value: s.to_string(),
        })
    }

    /// Field `col` of `row` as a finite number.
    pub fn finite(&self, row: &Row, col: usize) -> Result<f64, CsvError> {
        let v = self.number(row, col)?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(CsvError::NonFinite {
                file: self.file.clone(),
                row: row.line,
                column: self.column_name(col),
                value: row.get(col).to_string(),
            })
        }
    }

    /// Refuses a row with more fields than the header, naming the first extra one.
    pub fn no_extra_field(&self, row: &Row) -> Result<(), CsvError> {
        let n = self.header.len();
        if row.len() > n {
            return Err(CsvError::ExtraField {
                file: self.file.clone(),
                row: row.line,
                column: n + 1,
                value: row.get(n).to_string(),
                expected: n,
            });
        }
        Ok(())
    }

    /// The named columns as finite numbers, one vector per name, in the order asked. Every data
    /// row must have as many fields as the header.
    pub fn columns(&self, names: &[&str]) -> Result<Vec<Vec<f64>>, CsvError> {
        let idx = names
            .iter()
            .map(|n| self.column(n))
            .collect::<Result<Vec<_>, _>>()?;
        let mut out = vec![Vec::with_capacity(self.rows.len()); names.len()];
        for row in &self.rows {
            self.no_extra_field(row)?;
            if row.len() != self.header.len() {
                return Err(CsvError::FieldCount {
                    file: self.file.clone(),
                    row: row.line,
                    found: row.len(),
                    expected: self.header.len(),
                });
            }
            for (k, &c) in idx.iter().enumerate() {
                out[k].push(self.finite(row, c)?);
            }
        }
        Ok(out)
    }
}

/// The rows of `text` one at a time, the header first, with the rules of the module (comments
/// and blank lines skipped, fields trimmed, quotes plain): for files too large to hold as
/// [`CsvText`]. `file` names the text in errors.
pub fn rows<'a>(text: &'a str, file: &'a str) -> Rows<'a> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    Rows {
        reader: ::csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .quoting(false)
            .trim(::csv::Trim::All)
            .terminator(::csv::Terminator::Any(b'\n'))
            .from_reader(text.as_bytes()),
        bytes: text.as_bytes(),
        file,
        record: ::csv::StringRecord::new(),
        at: 0,
        line: 1,
    }
}

/// Iterator over the rows of a CSV text, from [`rows`].
pub struct Rows<'a> {
    reader: ::csv::Reader<&'a [u8]>,
    bytes: &'a [u8],
    file: &'a str,
    record: ::csv::StringRecord,
    // The line number of byte `at`, advanced record by record. The reader counts the empty
    // lines it skips into the next record, so a record's own line is found from its first byte
    // that is not a line end.
    at: usize,
    line: usize,
}

impl Iterator for Rows<'_> {
    type Item = Result<Row, CsvError>;

    fn next(&mut self) -> Option<Self::Item> {
        loop {
            match self.reader.read_record(&mut self.record) {
                Ok(false) => return None,
                Ok(true) => {}
                Err(e) => {
                    return Some(Err(CsvError::Syntax {
                        file: self.file.to_string(),
                        row: e.position().map_or(self.line, |p| p.line() as usize),
                        message: e.to_string(),
                    }))
                }
            }
            let mut start = self
                .record
                .position()
                .map_or(self.at, |p| p.byte() as usize)
                .clamp(self.at, self.bytes.len());
            while self.bytes.get(start) == Some(&b'\n') {
                start += 1;
            }
            self.line += self.bytes[self.at..start]
                .iter()
                .filter(|&&b| b == b'\n')
                .count();
            self.at = start;
            let first = self.record.get(0).unwrap_or("");
            let blank = self.record.len() <= 1 && first.is_empty();
            if blank || first.starts_with('#') {
                continue;
            }
            return Some(Ok(Row {
                line: self.line,
                fields: self.record.iter().map(str::to_string).collect(),
            }));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "# a comment\n\n  # indented comment, with a comma\ntime_s, speed_kmh\n0,0\n\n1, 2.5 \n# late comment\n2,3\r\n";

    #[test]
    fn comments_and_blank_lines_are_skipped_and_rows_keep_their_line_numbers() {
        let c = CsvText::parse(TEXT, "c.csv").unwrap();
        assert_eq!(c.header().fields(), ["time_s", "speed_kmh"]);
        assert_eq!(c.header().line(), 4);
        let lines: Vec<usize> = c.rows().iter().map(Row::line).collect();
        assert_eq!(lines, [5, 7, 9]);
        assert_eq!(c.rows()[1].fields(), ["1", "2.5"]);
        assert_eq!(c.rows()[2].fields(), ["2", "3"]);
    }

    #[test]
    fn the_row_iterator_yields_what_parse_keeps() {
        let c = CsvText::parse(TEXT, "c.csv").unwrap();
        let all: Vec<Row> = rows(TEXT, "c.csv").collect::<Result<_, _>>().unwrap();
        assert_eq!(all[0], *c.header());
        assert_eq!(all[1..], *c.rows());
    }

    #[test]
    fn named_columns_read_as_numbers() {
        let c = CsvText::parse(TEXT, "c.csv").unwrap();
        let cols = c.columns(&["speed_kmh", "time_s"]).unwrap();
        assert_eq!(cols, [vec![0.0, 2.5, 3.0], vec![0.0, 1.0, 2.0]]);
    }

    #[test]
    fn errors_name_file_row_column_and_value() {
        let c = CsvText::parse("t,v\n0,1\n1,abc\n", "x.csv").unwrap();
        let e = c.columns(&["t", "v"]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.csv: row 3, column `v`: `abc` is not a number"
        );
        let c = CsvText::parse("# c\nt,v\n0,NaN\n", "x.csv").unwrap();
        let e = c.columns(&["v"]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.csv: row 3, column `v`: `NaN` is not a finite number"
        );
        assert!(c.number(&c.rows()[0], 1).unwrap().is_nan());
        let e = c.columns(&["speed"]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "x.csv: row 2 (header) has no column `speed`; found: t,v"
        );
        let c = CsvText::parse("t,v\n0,1\n1\n", "x.csv").unwrap();
        let e = c.columns(&["t"]).unwrap_err();
        assert_eq!(e.to_string(), "x.csv: row 3: 1 fields, the header has 2");
        let c = CsvText::parse("t,v\n0,1,2\n", "x.csv").unwrap();
        let e = c.number(&c.rows()[0], 5).unwrap_err();
        assert!(
            matches!(e, CsvError::NotANumber { ref column, .. } if column == "6"),
            "{e}"
        );
    }

    #[test]
    fn a_byte_order_mark_and_crlf_line_ends_are_accepted() {
        let text = "\u{feff}time_s,speed_kmh\r\n# note\r\n\r\n0,0\r\n1,2.5\r\n";
        let c = CsvText::parse(text, "bom.csv").unwrap();
        assert_eq!(c.header().fields(), ["time_s", "speed_kmh"]);
        assert_eq!(c.header().line(), 1);
        let lines: Vec<usize> = c.rows().iter().map(Row::line).collect();
        assert_eq!(lines, [4, 5]);
        let cols = c.columns(&["time_s", "speed_kmh"]).unwrap();
        assert_eq!(cols, [vec![0.0, 1.0], vec![0.0, 2.5]]);
    }

    #[test]
    fn an_extra_field_is_refused_with_file_row_and_column() {
        let c = CsvText::parse("t,v\n0,1\n1,2,7\n", "x.csv").unwrap();
        let e = c.columns(&["t", "v"]).unwrap_err();
        assert_eq!(
            e,
            CsvError::ExtraField {
                file: "x.csv".into(),
                row: 3,
                column: 3,
                value: "7".into(),
                expected: 2
            }
        );
        assert_eq!(
            e.to_string(),
            "x.csv: row 3, column 3: extra field `7`; the header has 2 columns"
        );
    }

    #[test]
    fn a_duplicated_column_name_is_refused_with_file_row_and_column() {
        let e = CsvText::parse("# c\r\ntime_s,speed_kmh,time_s\n0,0,0\n", "d.csv").unwrap_err();
        assert_eq!(
            e.to_string(),
            "d.csv: row 2 (header): column `time_s` appears twice (columns 1 and 3); each column name must be unique"
        );
        // Empty header cells are not names.
        assert!(CsvText::parse("a,,\n1,2,3\n", "e.csv").is_ok());
    }

    #[test]
    fn quotes_are_plain_characters_and_an_empty_text_has_no_header() {
        let c = CsvText::parse("a,b\n\"1,2\"\n", "q.csv").unwrap();
        assert_eq!(c.rows()[0].fields(), ["\"1", "2\""]);
        let e = CsvText::parse("# only\n\n", "e.csv").unwrap_err();
        assert_eq!(e.to_string(), "e.csv: no header row");
    }

    #[test]
    fn a_missing_file_is_named() {
        let e = CsvText::read(Path::new("/nonexistent/dir/m.csv")).unwrap_err();
        assert!(matches!(e, CsvError::Io { .. }));
        assert!(
            e.to_string()
                .starts_with("/nonexistent/dir/m.csv: cannot read: "),
            "{e}"
        );
    }
}
