//! The rendered world's geometry: a rectangular room (floor, four walls, open sky above them)
//! in the target frame, blocks standing on its floor (crates, pillars: vertical faces at other
//! depths than the walls), and where a ray from a camera inside it first hits them.

use glam::{Vec2, Vec3};
use serde::{Deserialize, Serialize};

/// A rectangular room in the target frame (x, y in the plane, z up, the cameras at z = 0).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Room {
    pub x_min_m: f64,
    pub x_max_m: f64,
    pub y_min_m: f64,
    pub y_max_m: f64,
    /// The floor's height relative to the cameras, m (negative: below them).
    pub floor_z_m: f64,
    /// The walls' top relative to the cameras, m; the sky is above.
    pub top_z_m: f64,
}

/// A block standing on the room's floor: its footprint `[x0, x1] x [y0, y1]` (target frame,
/// m) and its top relative to the cameras (above them: the cameras never see a block's top).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Block {
    pub x_m: [f64; 2],
    pub y_m: [f64; 2],
    pub top_z_m: f64,
}

/// Most blocks a world may hold (each ray is tested against every one).
pub const MAX_BLOCKS: usize = 16;

impl Block {
    /// `Err` with the reason unless the block is a finite box inside `room`, standing on its
    /// floor and taller than the cameras.
    pub fn validate(&self, room: &Room) -> Result<(), String> {
        let [x0, x1] = self.x_m;
        let [y0, y1] = self.y_m;
        if ![x0, x1, y0, y1, self.top_z_m].iter().all(|v| v.is_finite()) {
            return Err("every bound of a block must be finite".into());
        }
        if !(x0 < x1 && y0 < y1) {
            return Err(format!(
                "x_m = [{x0}, {x1}], y_m = [{y0}, {y1}]: a block needs x0 < x1 and y0 < y1"
            ));
        }
        if !(x0 > room.x_min_m && x1 < room.x_max_m && y0 > room.y_min_m && y1 < room.y_max_m) {
            return Err(format!(
                "x_m = [{x0}, {x1}], y_m = [{y0}, {y1}] is not inside the room \
                 ([{}, {}] x [{}, {}])",
                room.x_min_m, room.x_max_m, room.y_min_m, room.y_max_m
            ));
        }
        if !(self.top_z_m > 0.0 && self.top_z_m <= room.top_z_m) {
            return Err(format!(
                "top_z_m = {}: a block rises above the cameras (> 0) and no higher than the \
                 walls ({})",
                self.top_z_m, room.top_z_m
            ));
        }
        Ok(())
    }

    /// Whether (x, y) is within `margin_m` of the block or inside it.
    pub fn near(&self, x: f64, y: f64, margin_m: f64) -> bool {
        x > self.x_m[0] - margin_m
            && x < self.x_m[1] + margin_m
            && y > self.y_m[0] - margin_m
            && y < self.y_m[1] + margin_m
    }

    /// Width and height (m) of its texture: its perimeter, floor to top.
    pub fn surface_size_m(&self, room: &Room) -> (f64, f64) {
        let (wx, wy) = (self.x_m[1] - self.x_m[0], self.y_m[1] - self.y_m[0]);
        (2.0 * (wx + wy), self.top_z_m - room.floor_z_m)
    }

    /// The world point of a point of its texture (u around the block, v above the floor).
    pub fn point(&self, room: &Room, uv_m: [f64; 2]) -> [f64; 3] {
        let [x0, x1] = self.x_m;
        let [y0, y1] = self.y_m;
        let (wx, wy) = (x1 - x0, y1 - y0);
        let [u, v] = uv_m;
        let z = room.floor_z_m + v;
        if u < wx {
            [x0 + u, y0, z]
        } else if u < wx + wy {
            [x1, y0 + (u - wx), z]
        } else if u < 2.0 * wx + wy {
            [x1 - (u - wx - wy), y1, z]
        } else {
            [x0, y1 - (u - 2.0 * wx - wy), z]
        }
    }

    pub(super) fn to_f32(self) -> BlockF32 {
        BlockF32 {
            x0: self.x_m[0] as f32,
            x1: self.x_m[1] as f32,
            y0: self.y_m[0] as f32,
            y1: self.y_m[1] as f32,
            top: self.top_z_m as f32,
        }
    }
}

/// A block in single precision, for the renderer's rays.
#[derive(Clone, Copy, Debug)]
pub(super) struct BlockF32 {
    x0: f32,
    x1: f32,
    y0: f32,
    y1: f32,
    top: f32,
}

impl BlockF32 {
    /// The ray parameter t (point origin + t dir) at which the ray enters the block's side, if
    /// it does between 0 and `t_max` below the block's top and above `floor`, with the hit.
    #[inline]
    pub(super) fn cast(
        &self,
        k: u8,
        origin: Vec2,
        dir: Vec3,
        len: f32,
        t_max: f32,
        floor: f32,
    ) -> Option<(f32, Hit)> {
        // Slabs in the plane: the entry is the later of the two near crossings.
        let slab = |o: f32, d: f32, lo: f32, hi: f32| -> Option<(f32, f32)> {
            if d != 0.0 {
                let (a, b) = ((lo - o) / d, (hi - o) / d);
                Some((a.min(b), a.max(b)))
            } else if o > lo && o < hi {
                Some((f32::NEG_INFINITY, f32::INFINITY))
            } else {
                None
            }
        };
        let (xn, xf) = slab(origin.x, dir.x, self.x0, self.x1)?;
        let (yn, yf) = slab(origin.y, dir.y, self.y0, self.y1)?;
        let t = xn.max(yn);
        if !(t > 0.0 && t <= xf.min(yf) && t < t_max) {
            return None;
        }
        let z = t * dir.z;
        if !(z >= floor && z <= self.top) {
            return None;
        }
        let p = origin + t * dir.truncate();
        let (wx, wy) = (self.x1 - self.x0, self.y1 - self.y0);
        // Which side, its position along the block's texture, and the distance to its
        // vertical edges.
        let (u, along, side, cos) = if xn > yn {
            if dir.x > 0.0 {
                // The x0 side, entered from -x.
                (2.0 * wx + wy + (self.y1 - p.y), self.y1 - p.y, wy, dir.x)
            } else {
                (wx + (p.y - self.y0), p.y - self.y0, wy, -dir.x)
            }
        } else if dir.y > 0.0 {
            // The y0 side, entered from -y.
            (p.x - self.x0, p.x - self.x0, wx, dir.y)
        } else {
            (wx + wy + (self.x1 - p.x), self.x1 - p.x, wx, -dir.y)
        };
        let v = z - floor;
        Some((
            t,
            Hit {
                surface: Surface::Block(k),
                uv_m: Vec2::new(u, v),
                distance_m: t * len,
                cos_incidence: cos / len,
                edge_m: along.min(side - along).min(v).min(self.top - z),
            },
        ))
    }
}

/// What a ray hits first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Surface {
    Floor,
    /// The wall at x = x_min (its texture runs along +y).
    WallXMin,
    /// The wall at x = x_max.
    WallXMax,
    /// The wall at y = y_min (its texture runs along +x).
    WallYMin,
    /// The wall at y = y_max.
    WallYMax,
    /// A face of block `k` of the world (its four sides share one texture, which runs around
    /// the block from the corner (x0, y0): along the y0 side, the x1 side, the y1 side, the x0
    /// side).
    Block(u8),
    /// Above the walls: no texture.
    Sky,
}

impl Surface {
    /// The textured surfaces, in the order of [`Room::surface_size_m`] and the world's textures.
    pub const TEXTURED: [Surface; 5] = [
        Surface::Floor,
        Surface::WallXMin,
        Surface::WallXMax,
        Surface::WallYMin,
        Surface::WallYMax,
    ];

    /// Index of the surface's texture: [`Surface::TEXTURED`]'s order, then the blocks'; `None`
    /// for the sky.
    #[inline]
    pub const fn index(self) -> Option<usize> {
        match self {
            Surface::Floor => Some(0),
            Surface::WallXMin => Some(1),
            Surface::WallXMax => Some(2),
            Surface::WallYMin => Some(3),
            Surface::WallYMax => Some(4),
            Surface::Block(k) => Some(Surface::TEXTURED.len() + k as usize),
            Surface::Sky => None,
        }
    }
}

/// A ray's first hit: the surface, the point in the surface's own 2D coordinates (m, from its
/// corner: floor (x - x_min, y - y_min); a wall (along the wall from its lower end, height above
/// the floor)), the ray length to it and the cosine of the incidence angle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    pub surface: Surface,
    pub uv_m: Vec2,
    /// Ray length to the hit; for the sky, to where the ray passes over the walls (infinite
    /// straight up).
    pub distance_m: f32,
    pub cos_incidence: f32,
    /// Distance (m) from the hit to the nearest edge of its surface; for the sky, the ray's
    /// height above the walls' top where it passes them. A pixel whose footprint is smaller
    /// sees one surface only, and its texture filter is all the anti-aliasing it needs.
    pub edge_m: f32,
}

impl Room {
    /// The room of the prototype that measured the image path (docs/METHOD.md): 30 x 36 m around
    /// the target, walls 14-26 m from it, 4 m tall from 0.5 m below the cameras.
    pub const DEFAULT: Room = Room {
        x_min_m: -15.0,
        x_max_m: 15.0,
        y_min_m: -22.0,
        y_max_m: 14.0,
        floor_z_m: -0.5,
        top_z_m: 3.5,
    };

    /// `Err` with the reason unless the room is a finite box with the cameras' plane strictly
    /// between floor and top.
    pub fn validate(&self) -> Result<(), String> {
        let all = [
            self.x_min_m,
            self.x_max_m,
            self.y_min_m,
            self.y_max_m,
            self.floor_z_m,
            self.top_z_m,
        ];
        if all.iter().any(|v| !v.is_finite()) {
            return Err("every bound of the room must be finite".into());
        }
        if !(self.x_min_m < self.x_max_m && self.y_min_m < self.y_max_m) {
            return Err("the room needs x_min_m < x_max_m and y_min_m < y_max_m".into());
        }
        if !(self.floor_z_m < 0.0 && self.top_z_m > 0.0) {
            return Err(
                "the cameras (z = 0) must be inside the room: floor_z_m < 0 < top_z_m".into(),
            );
        }
        Ok(())
    }

    /// Whether the point (x, y) is inside the room, at least `margin_m` from every wall.
    pub fn contains(&self, x: f64, y: f64, margin_m: f64) -> bool {
        x > self.x_min_m + margin_m
            && x < self.x_max_m - margin_m
            && y > self.y_min_m + margin_m
            && y < self.y_max_m - margin_m
    }

    /// Width and height (m) of each textured surface, in [`Surface::TEXTURED`] order.
    pub fn surface_size_m(&self) -> [(f64, f64); 5] {
        let (w, d, h) = (
            self.x_max_m - self.x_min_m,
            self.y_max_m - self.y_min_m,
            self.top_z_m - self.floor_z_m,
        );
        [(w, d), (d, h), (d, h), (w, h), (w, h)]
    }

    /// The world point (target frame) of a surface point of the room, for tests and plots
    /// (`None` for the sky and the blocks: `World::point` knows those).
    pub fn point(&self, surface: Surface, uv_m: [f64; 2]) -> Option<[f64; 3]> {
        let [u, v] = uv_m;
        let z = self.floor_z_m + v;
        Some(match surface {
            Surface::Floor => [self.x_min_m + u, self.y_min_m + v, self.floor_z_m],
            Surface::WallXMin => [self.x_min_m, self.y_min_m + u, z],
            Surface::WallXMax => [self.x_max_m, self.y_min_m + u, z],
            Surface::WallYMin => [self.x_min_m + u, self.y_min_m, z],
            Surface::WallYMax => [self.x_min_m + u, self.y_max_m, z],
            Surface::Sky | Surface::Block(_) => return None,
        })
    }

    /// The first hit of the ray from `origin` (in the plane z = 0, inside the room) along the
    /// world direction `dir` (any length, not zero).
    #[inline]
    pub fn cast(&self, origin: Vec2, dir: Vec3) -> Hit {
        self.bounds_f32().cast(origin, dir)
    }

    pub(super) fn bounds_f32(&self) -> RoomF32 {
        RoomF32 {
            x_min: self.x_min_m as f32,
            x_max: self.x_max_m as f32,
            y_min: self.y_min_m as f32,
            y_max: self.y_max_m as f32,
            floor: self.floor_z_m as f32,
            top: self.top_z_m as f32,
        }
    }
}

/// The room's bounds in single precision, converted once per world (the renderer casts
/// millions of rays a frame).
#[derive(Clone, Copy, Debug)]
pub(super) struct RoomF32 {
    x_min: f32,
    x_max: f32,
    y_min: f32,
    y_max: f32,
    floor: f32,
    top: f32,
}

impl RoomF32 {
    #[inline]
    pub(super) fn cast(&self, origin: Vec2, dir: Vec3) -> Hit {
        self.cast_with_length(origin, dir, dir.length())
    }

    /// [`cast`](Self::cast) for a ray whose length the caller knows (1 for the renderer's
    /// element rays: a square root and two divisions fewer per ray).
    #[inline]
    pub(super) fn cast_with_length(&self, origin: Vec2, dir: Vec3, len: f32) -> Hit {
        let b = self;
        // The wall the ray meets in the plane: the nearer of the x and y walls ahead of it.
        let (tx, wx) = if dir.x > 0.0 {
            ((b.x_max - origin.x) / dir.x, Surface::WallXMax)
        } else if dir.x < 0.0 {
            ((b.x_min - origin.x) / dir.x, Surface::WallXMin)
        } else {
            (f32::INFINITY, Surface::WallXMax)
        };
        let (ty, wy) = if dir.y > 0.0 {
            ((b.y_max - origin.y) / dir.y, Surface::WallYMax)
        } else if dir.y < 0.0 {
            ((b.y_min - origin.y) / dir.y, Surface::WallYMin)
        } else {
            (f32::INFINITY, Surface::WallYMax)
        };
        let (t, wall) = if tx < ty { (tx, wx) } else { (ty, wy) };
        let z = if t.is_finite() {
            t * dir.z
        } else if dir.z < 0.0 {
            f32::NEG_INFINITY
        } else {
            f32::INFINITY
        };
        if z < b.floor {
            let t = b.floor / dir.z;
            let p = origin + t * dir.truncate();
            let edge = (p.x - b.x_min)
                .min(b.x_max - p.x)
                .min(p.y - b.y_min)
                .min(b.y_max - p.y);
            return Hit {
                surface: Surface::Floor,
                uv_m: Vec2::new(p.x - b.x_min, p.y - b.y_min),
                distance_m: t * len,
                cos_incidence: -dir.z / len,
                edge_m: edge,
            };
        }
        if z > b.top {
            return Hit {
                surface: Surface::Sky,
                uv_m: Vec2::ZERO,
                distance_m: t * len,
                cos_incidence: 1.0,
                edge_m: z - b.top,
            };
        }
        let p = origin + t * dir.truncate();
        let v = z - b.floor;
        let (u, length, cos) = match wall {
            Surface::WallXMin | Surface::WallXMax => {
                (p.y - b.y_min, b.y_max - b.y_min, dir.x.abs())
            }
            _ => (p.x - b.x_min, b.x_max - b.x_min, dir.y.abs()),
        };
        Hit {
            surface: wall,
            uv_m: Vec2::new(u, v),
            distance_m: t * len,
            cos_incidence: cos / len,
            edge_m: u.min(length - u).min(v).min(b.top - z),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textured_surfaces_are_indexed_in_order() {
        for (i, s) in Surface::TEXTURED.iter().enumerate() {
            assert_eq!(s.index(), Some(i));
        }
        assert_eq!(Surface::Sky.index(), None);
    }

    #[test]
    fn rays_hit_what_the_box_says() {
        let room = Room::DEFAULT;
        let o = Vec2::new(1.0, -2.0);
        // Straight ahead (+y), level: the y_max wall, 16 m away, at the cameras' height.
        let h = room.cast(o, Vec3::new(0.0, 1.0, 0.0));
        assert_eq!(h.surface, Surface::WallYMax);
        assert!((h.distance_m - 16.0).abs() < 1e-5);
        assert!((h.uv_m - Vec2::new(16.0, 0.5)).length() < 1e-5);
        // Straight down: the floor below the camera, 0.5 m.
        let h = room.cast(o, Vec3::new(0.0, 0.0, -2.0));
        assert_eq!(h.surface, Surface::Floor);
        assert!((h.distance_m - 0.5).abs() < 1e-6 && (h.cos_incidence - 1.0).abs() < 1e-6);
        assert!((h.uv_m - Vec2::new(16.0, 20.0)).length() < 1e-5);
        // Up: sky. Along -x and slightly up: the x_min wall.
        assert_eq!(room.cast(o, Vec3::Z).surface, Surface::Sky);
        let h = room.cast(o, Vec3::new(-1.0, 0.0, 0.1));
        assert_eq!(h.surface, Surface::WallXMin);
        assert!((h.uv_m - Vec2::new(20.0, 2.1)).length() < 1e-5);
        // Edges: the camera is 0.5 m above the floor, so a wall hit at its height is 0.5 m
        // from the wall's lower edge; the floor below the camera at (1, -2) is 14 m from its
        // nearest edge, the x_max wall.
        let ahead = room.cast(o, Vec3::new(0.0, 1.0, 0.0));
        assert!((ahead.edge_m - 0.5).abs() < 1e-5, "{}", ahead.edge_m);
        let below = room.cast(o, Vec3::new(0.0, 0.0, -1.0));
        assert!((below.edge_m - 14.0).abs() < 1e-4, "{}", below.edge_m);
        // Just above the walls: the sky, 0.1 m above their top 16 m away.
        let over = room.cast(o, Vec3::new(0.0, 16.0, 3.6));
        assert_eq!(over.surface, Surface::Sky);
        assert!((over.edge_m - 0.1).abs() < 1e-4, "{}", over.edge_m);
        // Every hit point is the ray's point at its distance.
        for dir in [
            Vec3::new(0.3, -0.8, -0.05),
            Vec3::new(-0.9, 0.4, 0.12),
            Vec3::new(0.5, 0.5, -0.3),
        ] {
            let h = room.cast(o, dir);
            let p = room
                .point(h.surface, [f64::from(h.uv_m.x), f64::from(h.uv_m.y)])
                .unwrap();
            let q = o.extend(0.0) + dir.normalize() * h.distance_m;
            let p = Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32);
            assert!((p - q).length() < 1e-4, "{dir}: {p} vs {q}");
        }
    }

    #[test]
    fn a_room_that_does_not_hold_the_cameras_is_refused() {
        assert!(Room::DEFAULT.validate().is_ok());
        let low = Room {
            top_z_m: -0.1,
            ..Room::DEFAULT
        };
        assert!(
            low.validate()
                .unwrap_err()
                .contains("floor_z_m < 0 < top_z_m")
        );
        let flat = Room {
            x_max_m: -15.0,
            ..Room::DEFAULT
        };
        assert!(flat.validate().is_err());
        let nan = Room {
            y_min_m: f64::NAN,
            ..Room::DEFAULT
        };
        assert!(nan.validate().unwrap_err().contains("finite"));
    }
}
