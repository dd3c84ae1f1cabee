//! Event-based Harris (Vasco, Glover and Bartolozzi, IROS 2016, "Fast event-based Harris corner
//! detection exploiting the advantages of event-driven cameras"): per polarity, a binary surface of
//! the most recent events (a pixel is 1 while it is among the last `window` events of that
//! polarity); on each event, the Harris score of the 9 x 9 patch of that surface around it (Sobel
//! gradients, Gaussian-weighted structure tensor, `det - k trace²`); the event is a corner above
//! `threshold`.

use super::{Event, EventApp, Sensor};
use std::collections::VecDeque;

/// Half the patch: the patch is `2 R + 1` pixels square.
pub const R: i32 = 4;

/// The detector's parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HarrisParams {
    /// Events per polarity on the surface (Vasco et al. use a few thousand on a 304 x 240 sensor).
    pub window: usize,
    /// Harris' `k`.
    pub k: f32,
    /// Score above which an event is a corner. The surface is binary and the tensor is divided by
    /// 16 (Sobel's gain squared): a filled quadrant of the patch scores 3.3, an L of one-pixel lines
    /// 1.4, a straight edge -0.65, a line -0.37, an isolated event 0.13. At 2.5 on the DAVIS346
    /// recording of the `aedat` crate, 8 % of events are corners.
    pub threshold: f32,
}

impl Default for HarrisParams {
    fn default() -> Self {
        HarrisParams { window: 2000, k: 0.04, threshold: 2.5 }
    }
}

/// One polarity's surface of active events.
#[derive(Debug, Clone)]
struct Surface {
    active: Vec<u8>,
    queue: VecDeque<usize>,
}

/// Gaussian weights (sigma 1) of the 7 x 7 gradient region inside the patch.
fn weights() -> [[f32; 7]; 7] {
    let mut w = [[0.0; 7]; 7];
    for (i, row) in w.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            let (di, dj) = (i as f32 - 3.0, j as f32 - 3.0);
            *v = (-(di * di + dj * dj) / 2.0).exp();
        }
    }
    w
}

/// The detector.
#[derive(Debug, Clone)]
pub struct Harris {
    sensor: Sensor,
    params: HarrisParams,
    surfaces: [Surface; 2],
    weights: [[f32; 7]; 7],
}

impl Harris {
    pub fn new(sensor: Sensor, params: HarrisParams) -> Harris {
        let surface = Surface { active: vec![0; sensor.pixels()], queue: VecDeque::with_capacity(params.window + 1) };
        Harris { sensor, params, surfaces: [surface.clone(), surface], weights: weights() }
    }

    /// Adds the event to its polarity's surface (dropping the oldest beyond the window).
    pub fn add(&mut self, e: &Event) -> bool {
        let Some(i) = self.sensor.index(e.x, e.y) else { return false };
        let s = &mut self.surfaces[usize::from(e.on)];
        s.active[i] = s.active[i].saturating_add(1);
        s.queue.push_back(i);
        if s.queue.len() > self.params.window
            && let Some(old) = s.queue.pop_front()
        {
            s.active[old] = s.active[old].saturating_sub(1);
        }
        true
    }

    /// Whether the surface of `on` is active at (x, y) (off the sensor: no).
    pub fn active(&self, on: bool, x: i32, y: i32) -> bool {
        if x < 0 || y < 0 {
            return false;
        }
        let (x, y) = (x as u16, y as u16);
        self.sensor.index(x, y).is_some_and(|i| self.surfaces[usize::from(on)].active[i] > 0)
    }

    /// The Harris score of the patch around (x, y) on the surface of `on`.
    pub fn score(&self, on: bool, x: i32, y: i32) -> f32 {
        let mut patch = [[0f32; 9]; 9];
        for (dy, row) in patch.iter_mut().enumerate() {
            for (dx, v) in row.iter_mut().enumerate() {
                *v = f32::from(u8::from(self.active(on, x + dx as i32 - R, y + dy as i32 - R)));
            }
        }
        let (mut a, mut b, mut c) = (0f32, 0f32, 0f32);
        for i in 1..8 {
            for j in 1..8 {
                let p = |di: i32, dj: i32| patch[(i as i32 + di) as usize][(j as i32 + dj) as usize];
                let gx = (p(-1, 1) + 2.0 * p(0, 1) + p(1, 1)) - (p(-1, -1) + 2.0 * p(0, -1) + p(1, -1));
                let gy = (p(1, -1) + 2.0 * p(1, 0) + p(1, 1)) - (p(-1, -1) + 2.0 * p(-1, 0) + p(-1, 1));
                let w = self.weights[i - 1][j - 1];
                a += w * gx * gx;
                b += w * gx * gy;
                c += w * gy * gy;
            }
        }
        // Normalised so the score reads in units of a fully contrasted patch edge.
        let (a, b, c) = (a / 16.0, b / 16.0, c / 16.0);
        a * c - b * b - self.params.k * (a + c) * (a + c)
    }

    /// Adds the event, then whether it is a corner.
    pub fn detect(&mut self, e: &Event) -> bool {
        self.add(e) && self.score(e.on, i32::from(e.x), i32::from(e.y)) > self.params.threshold
    }
}

impl EventApp for Harris {
    fn process(&mut self, e: &Event) -> bool {
        self.detect(e)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Events of a shape's moving outline: each step, every pixel of the shape's edge fires ON.
    pub(crate) fn sweep(pixels: impl Fn(i32) -> Vec<(i32, i32)>, steps: i32) -> Vec<Event> {
        let mut t = 0;
        let mut out = Vec::new();
        for s in 0..steps {
            for (x, y) in pixels(s) {
                t += 10;
                out.push(Event { t_us: t, x: x as u16, y: y as u16, on: true });
            }
        }
        out
    }

    /// An L: a filled quadrant whose corner is at (cx, cy), moving right with `s`.
    pub(crate) fn l_corner(s: i32) -> Vec<(i32, i32)> {
        let (cx, cy) = (30 + s, 30);
        let mut px = Vec::new();
        // The vertical edge (the quadrant's right side) and the horizontal edge (its top).
        for y in cy..cy + 20 {
            px.push((cx, y));
        }
        for x in cx - 20..cx {
            px.push((x, cy));
        }
        px
    }

    pub(crate) fn straight_edge(s: i32) -> Vec<(i32, i32)> {
        (10..70).map(|y| (30 + s, y)).collect()
    }

    #[test]
    fn an_l_corner_is_found_near_its_tip_and_a_straight_edge_is_not() {
        let sensor = Sensor { width: 100, height: 100 };
        let mut h = Harris::new(sensor, HarrisParams::default());
        let corners: Vec<Event> = sweep(l_corner, 10).into_iter().filter(|e| h.detect(e)).collect();
        // Found at the tip as it moves: the last step's tip (39, 30) has a corner within 2 pixels,
        // and most corners lie within 3 pixels of the tip's path (y = 30, x from 30 to 39); the
        // others are the far corners of the region the sweep left on the surface.
        let near = |c: &Event, x0: i32, x1: i32| {
            (i32::from(c.y) - 30).abs() <= 3 && i32::from(c.x) >= x0 - 3 && i32::from(c.x) <= x1 + 3
        };
        assert!(corners.iter().any(|c| near(c, 37, 41) && (i32::from(c.y) - 30).abs() <= 2), "{corners:?}");
        let on_path = corners.iter().filter(|c| near(c, 30, 39)).count();
        assert!(on_path * 2 > corners.len(), "{on_path} of {} corners on the tip's path", corners.len());
        let mut h = Harris::new(sensor, HarrisParams::default());
        let edge: Vec<Event> = sweep(straight_edge, 10).into_iter().filter(|e| h.detect(e)).collect();
        // The edge's two ends are corners of the outline; its middle (rows 20 to 60) is not.
        assert!(edge.iter().all(|e| !(20..60).contains(&e.y)), "{} corners in the middle of an edge", edge.len());
    }
}
