//! Deduplicated network inputs: exploration data repeats the same
//! sub-region contents many times, so each distinct row is stored (and run
//! through a network) once, and every step refers to it by id.

/// A network input value: stored compactly, compared exactly, read as `f32`.
pub trait RowValue: Copy + PartialEq + Send + Sync {
    /// The value's exact bits, for hashing.
    fn bits(self) -> u64;
    fn value(self) -> f32;
}

impl RowValue for f32 {
    fn bits(self) -> u64 {
        u64::from(self.to_bits())
    }
    fn value(self) -> f32 {
        self
    }
}

/// A gray pixel: the platformer's observations are 8-bit luma over 255, so
/// storing the byte loses nothing and takes a quarter of the memory.
impl RowValue for u8 {
    fn bits(self) -> u64 {
        u64::from(self)
    }
    fn value(self) -> f32 {
        f32::from(self) / 255.0
    }
}

impl RowValue for u32 {
    fn bits(self) -> u64 {
        u64::from(self)
    }
    fn value(self) -> f32 {
        self as f32
    }
}

/// A fast, non-cryptographic hash of a row (rows are compared in full on a match).
fn row_hash<T: RowValue>(row: &[T]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for v in row {
        h = (h.rotate_left(5) ^ v.bits()).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
    h
}

/// Passes a `u64` hash through unchanged, for maps keyed by [`row_hash`].
#[derive(Debug, Default, Clone, Copy)]
struct PassThrough(u64);

impl std::hash::Hasher for PassThrough {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 << 8) | u64::from(b);
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = v;
    }
}

/// The distinct network input rows of a dataset and, per step row, which one
/// it is. Sub-regions repeat a lot (the same object seen from many places), so
/// the network runs once per distinct row and the batch gathers its outputs:
/// the same loss and gradients as running every row, for a fraction of the work.
#[derive(Debug, Clone)]
pub struct RowTable<T = f32> {
    pub row_dim: usize,
    /// `distinct x row_dim`.
    pub rows: Vec<T>,
    /// Per step row (step-major, `rows_per_step` per step): index into `rows`.
    pub ids: Vec<u32>,
}

impl<T: RowValue> RowTable<T> {
    pub fn build(values: &[T], row_dim: usize) -> Self {
        let mut b = RowTableBuilder::new(row_dim);
        for r in values.chunks(row_dim) {
            b.push(r);
        }
        b.finish()
    }

    pub fn distinct(&self) -> usize {
        self.rows.len() / self.row_dim.max(1)
    }

    pub fn row(&self, id: usize) -> &[T] {
        &self.rows[id * self.row_dim..(id + 1) * self.row_dim]
    }
}

/// Builds a [`RowTable`] row by row, so a large dataset never holds its repeated rows.
#[derive(Debug)]
pub struct RowTableBuilder<T: RowValue> {
    table: RowTable<T>,
    /// Row hash to the ids of the distinct rows with that hash.
    seen: std::collections::HashMap<u64, Vec<u32>, std::hash::BuildHasherDefault<PassThrough>>,
}

impl<T: RowValue> RowTableBuilder<T> {
    pub fn new(row_dim: usize) -> Self {
        Self {
            table: RowTable {
                row_dim,
                rows: Vec::new(),
                ids: Vec::new(),
            },
            seen: Default::default(),
        }
    }

    /// Appends one step row; returns its id (a new row gets the next one).
    pub fn push(&mut self, row: &[T]) -> u32 {
        let t = &mut self.table;
        let same = self.seen.entry(row_hash(row)).or_default();
        let found = same
            .iter()
            .copied()
            .find(|&id| &t.rows[id as usize * t.row_dim..(id as usize + 1) * t.row_dim] == row);
        let id = found.unwrap_or_else(|| {
            t.rows.extend_from_slice(row);
            let id = (t.rows.len() / t.row_dim - 1) as u32;
            same.push(id);
            id
        });
        t.ids.push(id);
        id
    }

    /// Adds a row to the table without a step using it (yet); returns its id.
    pub fn add(&mut self, row: &[T]) -> u32 {
        let id = self.push(row);
        self.table.ids.pop();
        id
    }

    pub fn finish(self) -> RowTable<T> {
        self.table
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn row_tables_store_each_distinct_row_once_and_map_every_row_to_it() {
        let rows: Vec<u8> = [
            [1, 2, 3],
            [4, 5, 6],
            [1, 2, 3],
            [0, 0, 0],
            [4, 5, 6],
            [3, 2, 1],
        ]
        .concat();
        let t = RowTable::build(&rows, 3);
        assert_eq!(t.distinct(), 4);
        assert_eq!(t.ids, vec![0, 1, 0, 2, 1, 3]);
        for (k, &id) in t.ids.iter().enumerate() {
            assert_eq!(t.row(id as usize), &rows[k * 3..k * 3 + 3]);
        }
        // Floats compare by their bits: 0.0 and -0.0 are different inputs.
        let f = RowTable::build(&[0.0f32, -0.0, 0.0], 1);
        assert_eq!(f.ids, vec![0, 1, 0]);
    }
}
