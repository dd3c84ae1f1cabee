//! The configuration space of one robot: CPU frequencies by motor levels, and a cell of it.

use crate::units::{Khz, MetresPerSecond};

/// One configuration of the grid: a CPU frequency index and a motor level index.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub struct Cell {
    /// Index into [`Grid::freqs`].
    pub freq: usize,
    /// Index into [`Grid::speeds`].
    pub level: usize,
}

impl Cell {
    /// A cell from its two indices.
    pub const fn new(freq: usize, level: usize) -> Self {
        Self { freq, level }
    }
}

/// The configuration space of one robot: its CPU frequency table and its motor levels.
///
/// Both lists are strictly increasing and non-empty (checked where a grid is built from a file).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    /// Available CPU frequencies, ascending.
    pub freqs: Vec<Khz>,
    /// Steady-state speed of each motor level, ascending.
    pub speeds: Vec<MetresPerSecond>,
}

impl Grid {
    /// Highest frequency index.
    pub fn max_freq(&self) -> usize {
        self.freqs.len().saturating_sub(1)
    }

    /// Highest motor level index.
    pub fn max_level(&self) -> usize {
        self.speeds.len().saturating_sub(1)
    }

    /// The middle frequency index (the paper's "medium V/f").
    pub fn mid_freq(&self) -> usize {
        self.max_freq() / 2
    }

    /// The middle motor level (the paper's "medium speed").
    pub fn mid_level(&self) -> usize {
        self.max_level() / 2
    }

    /// Whether the cell lies inside the grid.
    pub fn contains(&self, cell: Cell) -> bool {
        cell.freq < self.freqs.len() && cell.level < self.speeds.len()
    }

    /// The frequency of a cell.
    pub fn freq(&self, cell: Cell) -> Khz {
        self.freqs[cell.freq.min(self.max_freq())]
    }

    /// The steady-state speed of a cell.
    pub fn speed(&self, cell: Cell) -> MetresPerSecond {
        self.speeds[cell.level.min(self.max_level())]
    }

    /// Index of an exact frequency of the table.
    pub fn freq_index(&self, f: Khz) -> Option<usize> {
        self.freqs.iter().position(|&x| x == f)
    }

    /// Index of the motor level whose speed matches `v` (within 0.5 mm/s).
    pub fn level_index(&self, v: MetresPerSecond) -> Option<usize> {
        self.speeds.iter().position(|s| (s.0 - v.0).abs() < 5e-4)
    }

    /// The up to eight neighbours of a cell (frequency and/or level one step away), in a fixed order.
    pub fn neighbours(&self, c: Cell) -> Vec<Cell> {
        let mut out = Vec::with_capacity(8);
        for df in [-1i64, 0, 1] {
            for dl in [-1i64, 0, 1] {
                if df == 0 && dl == 0 {
                    continue;
                }
                let f = c.freq as i64 + df;
                let l = c.level as i64 + dl;
                if f >= 0 && l >= 0 && (f as usize) < self.freqs.len() && (l as usize) < self.speeds.len() {
                    out.push(Cell::new(f as usize, l as usize));
                }
            }
        }
        out
    }
}
