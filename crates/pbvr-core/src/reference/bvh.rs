//! A bounding volume hierarchy over cell bounding boxes, and the lines that query it.
//!
//! Built top-down by median splits: a node's items are split at the median of their box
//! centres along the longest axis of the centres' bounds (ties ordered by item index, so the
//! tree depends only on the boxes), until at most [`LEAF_SIZE`] items remain.

use crate::geometry::Vec3;

/// Items per leaf, at most.
pub const LEAF_SIZE: usize = 8;

/// An axis-aligned box `[lo, hi]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    pub lo: Vec3,
    pub hi: Vec3,
}

impl Aabb {
    pub const EMPTY: Aabb = Aabb { lo: [f64::INFINITY; 3], hi: [f64::NEG_INFINITY; 3] };

    pub fn of_points(points: &[Vec3]) -> Aabb {
        points.iter().fold(Aabb::EMPTY, |b, p| b.grow(*p))
    }

    pub fn grow(mut self, p: Vec3) -> Aabb {
        for k in 0..3 {
            self.lo[k] = self.lo[k].min(p[k]);
            self.hi[k] = self.hi[k].max(p[k]);
        }
        self
    }

    pub fn union(self, o: &Aabb) -> Aabb {
        self.grow(o.lo).grow(o.hi)
    }

    fn centre(&self, k: usize) -> f64 {
        0.5 * (self.lo[k] + self.hi[k])
    }
}

/// A line `p(z) = origin + z direction` restricted to `z in [z_min, z_max]`, prepared for slab
/// tests against boxes.
#[derive(Clone, Copy, Debug)]
pub struct Line {
    pub origin: Vec3,
    pub direction: Vec3,
    pub z_min: f64,
    pub z_max: f64,
    inverse: Vec3,
}

impl Line {
    pub fn new(origin: Vec3, direction: Vec3, z_min: f64, z_max: f64) -> Line {
        Line { origin, direction, z_min, z_max, inverse: direction.map(|d| 1.0 / d) }
    }

    #[inline]
    pub fn at(&self, z: f64) -> Vec3 {
        [
            self.origin[0] + z * self.direction[0],
            self.origin[1] + z * self.direction[1],
            self.origin[2] + z * self.direction[2],
        ]
    }

    /// The parameter interval in which the line is inside `b` (boundary included), within
    /// `[z_min, z_max]`, or `None`.
    #[inline]
    pub fn clip(&self, b: &Aabb) -> Option<(f64, f64)> {
        let (mut t0, mut t1) = (self.z_min, self.z_max);
        for k in 0..3 {
            if self.direction[k] == 0.0 {
                if self.origin[k] < b.lo[k] || self.origin[k] > b.hi[k] {
                    return None;
                }
                continue;
            }
            let a = (b.lo[k] - self.origin[k]) * self.inverse[k];
            let c = (b.hi[k] - self.origin[k]) * self.inverse[k];
            let (near, far) = if a <= c { (a, c) } else { (c, a) };
            t0 = t0.max(near);
            t1 = t1.min(far);
            if t0 > t1 {
                return None;
            }
        }
        Some((t0, t1))
    }
}

#[derive(Clone, Copy, Debug)]
struct Node {
    bounds: Aabb,
    /// Leaf: first item in `Bvh::items`; inner node: index of the left child (the right child
    /// follows the left subtree, at `right`).
    first: u32,
    /// Leaf: item count (> 0); inner node: 0.
    count: u32,
    right: u32,
}

/// The hierarchy: nodes in depth-first order, leaves referring to runs of `items`.
#[derive(Clone, Debug)]
pub struct Bvh {
    nodes: Vec<Node>,
    items: Vec<u32>,
}

impl Bvh {
    /// A hierarchy over `boxes`; queries report indices into `boxes`.
    pub fn build(boxes: &[Aabb]) -> Bvh {
        let mut items: Vec<u32> = (0..boxes.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * boxes.len() / LEAF_SIZE + 1);
        if !boxes.is_empty() {
            build_node(boxes, &mut items, 0, &mut nodes);
        }
        Bvh { nodes, items }
    }

    pub fn len(&self) -> usize {
        self.items.len()
    }

    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// Call `visit(item)` for every item in a leaf whose box the line meets (each item once,
    /// in an order that depends only on the tree and the line). `stack` is scratch space.
    #[inline]
    pub fn for_each_candidate(&self, line: &Line, stack: &mut Vec<u32>, mut visit: impl FnMut(u32)) {
        if self.nodes.is_empty() {
            return;
        }
        stack.clear();
        stack.push(0);
        while let Some(n) = stack.pop() {
            let node = &self.nodes[n as usize];
            if line.clip(&node.bounds).is_none() {
                continue;
            }
            if node.count > 0 {
                for &item in &self.items[node.first as usize..(node.first + node.count) as usize] {
                    visit(item);
                }
            } else {
                stack.push(node.right);
                stack.push(node.first);
            }
        }
    }
}

/// Build the subtree over `items` (whose first entry is at `offset` in the full item list);
/// returns its node index.
fn build_node(boxes: &[Aabb], items: &mut [u32], offset: usize, nodes: &mut Vec<Node>) -> u32 {
    let bounds = items.iter().fold(Aabb::EMPTY, |b, &i| b.union(&boxes[i as usize]));
    let index = nodes.len() as u32;
    nodes.push(Node { bounds, first: offset as u32, count: items.len() as u32, right: 0 });
    if items.len() <= LEAF_SIZE {
        return index;
    }
    let centres = items.iter().fold(Aabb::EMPTY, |b, &i| {
        let c = &boxes[i as usize];
        b.grow([c.centre(0), c.centre(1), c.centre(2)])
    });
    let axis =
        (0..3).max_by(|&a, &b| (centres.hi[a] - centres.lo[a]).total_cmp(&(centres.hi[b] - centres.lo[b]))).unwrap();
    let mid = items.len() / 2;
    items.select_nth_unstable_by(mid, |&a, &b| {
        boxes[a as usize].centre(axis).total_cmp(&boxes[b as usize].centre(axis)).then(a.cmp(&b))
    });
    let (left, right) = items.split_at_mut(mid);
    let l = build_node(boxes, left, offset, nodes);
    let r = build_node(boxes, right, offset + mid, nodes);
    nodes[index as usize] = Node { bounds, first: l, count: 0, right: r };
    index
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::random::Stream;

    #[test]
    fn queries_find_exactly_the_boxes_a_line_meets() {
        let mut rng = Stream::new(7, 0, 0);
        let boxes: Vec<Aabb> = (0..500)
            .map(|_| {
                let c = [rng.uniform() * 10.0, rng.uniform() * 10.0, rng.uniform() * 10.0];
                let h = [rng.uniform() * 0.5, rng.uniform() * 0.5, rng.uniform() * 0.5];
                Aabb { lo: [c[0] - h[0], c[1] - h[1], c[2] - h[2]], hi: [c[0] + h[0], c[1] + h[1], c[2] + h[2]] }
            })
            .collect();
        let bvh = Bvh::build(&boxes);
        assert_eq!(bvh.len(), 500);
        let mut stack = vec![];
        for trial in 0..200 {
            let o = [rng.uniform() * 10.0, rng.uniform() * 10.0, -1.0];
            let mut d = [rng.uniform() - 0.5, rng.uniform() - 0.5, 1.0];
            if trial % 4 == 0 {
                d = [0.0, 0.0, 1.0]; // axis-aligned: zero direction components
            }
            let line = Line::new(o, d, f64::NEG_INFINITY, f64::INFINITY);
            let mut found = vec![];
            bvh.for_each_candidate(&line, &mut stack, |i| {
                if line.clip(&boxes[i as usize]).is_some() {
                    found.push(i)
                }
            });
            found.sort();
            let brute: Vec<u32> = (0..500).filter(|&i| line.clip(&boxes[i as usize]).is_some()).collect();
            assert_eq!(found, brute);
        }
    }
}
