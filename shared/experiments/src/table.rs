//! The one table writer of the reports: a header and rows of already formatted cells, written as
//! a markdown table (the `.md` reports) or as CSV through the `csv` crate (the `.csv` files,
//! quoted where a cell needs it).

/// A table of formatted cells.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Table {
    header: Vec<String>,
    rows: Vec<Vec<String>>,
}

impl Table {
    pub fn new<S: Into<String>>(header: impl IntoIterator<Item = S>) -> Self {
        Self {
            header: header.into_iter().map(Into::into).collect(),
            rows: Vec::new(),
        }
    }

    /// Appends a row; it must have one cell per column.
    pub fn push(&mut self, row: Vec<String>) {
        debug_assert_eq!(row.len(), self.header.len(), "row width");
        self.rows.push(row);
    }

    pub fn len(&self) -> usize {
        self.rows.len()
    }

    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// As a markdown table (header, separator, one line per row; `|` in a cell escaped).
    pub fn markdown(&self) -> String {
        let line = |cells: &[String]| {
            let cells: Vec<String> = cells.iter().map(|c| c.replace('|', "\\|")).collect();
            format!("| {} |\n", cells.join(" | "))
        };
        let mut s = line(&self.header);
        s.push_str(&format!("|{}\n", "---|".repeat(self.header.len())));
        for r in &self.rows {
            s.push_str(&line(r));
        }
        s
    }

    /// As CSV with a header line.
    pub fn csv(&self) -> String {
        let mut w = csv::Writer::from_writer(Vec::new());
        // Writing to memory cannot fail; a row of the wrong width is a bug caught above.
        for r in std::iter::once(&self.header).chain(&self.rows) {
            w.write_record(r).expect("csv into memory");
        }
        String::from_utf8(w.into_inner().expect("csv into memory")).expect("cells are UTF-8")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_and_csv_of_one_table() {
        let mut t = Table::new(["a", "b"]);
        t.push(vec!["1".into(), "x|y".into()]);
        t.push(vec!["2".into(), "p, q".into()]);
        assert_eq!(
            t.markdown(),
            "| a | b |\n|---|---|\n| 1 | x\\|y |\n| 2 | p, q |\n"
        );
        assert_eq!(t.csv(), "a,b\n1,x|y\n2,\"p, q\"\n");
        assert_eq!(t.len(), 2);
    }
}
