//! The room around the table: four walls and optional floor obstacles, as a second rapier
//! collider set beside [`SceneWorld`]'s, so that the LiDAR sees them while the camera's
//! visibility queries (table, floor, objects) stay exactly as they were.

use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

/// Height of the walls: well above any scanner.
pub const WALL_HEIGHT: f32 = 2.0;
/// Thickness of the walls, metres.
pub const WALL_THICKNESS: f32 = 0.10;

/// A round obstacle standing on the floor (a bin, a bag, a chair leg).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Obstacle {
    /// Centre's world x, metres.
    pub x: f32,
    /// Centre's world y, metres.
    pub y: f32,
    /// Radius, metres.
    pub radius: f32,
    /// Height above the floor, metres.
    pub height: f32,
}

/// A rectangular room, its inner faces at `centre ± half_extent`, with obstacles on the floor.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Room {
    /// World (x, y) of the room's centre, metres.
    pub centre: [f32; 2],
    /// Half the room's inner width along x and y, metres.
    pub half_extent: [f32; 2],
    /// Obstacles standing on the floor.
    pub obstacles: Vec<Obstacle>,
}

impl Default for Room {
    /// A 5 m x 5 m room centred on the table, no obstacles.
    fn default() -> Self {
        Room { centre: [0.0, 0.0], half_extent: [2.5, 2.5], obstacles: Vec::new() }
    }
}

impl Room {
    /// The room with `o` added to its obstacles.
    pub fn with_obstacle(mut self, o: Obstacle) -> Self {
        self.obstacles.push(o);
        self
    }
}

/// What a room collider stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoomBody {
    /// One of the four walls.
    Wall,
    /// Index into [`Room::obstacles`].
    Obstacle(usize),
}

/// The room's colliders, ready for ray queries.
pub struct RoomWorld {
    world: PhysicsWorld,
}

impl RoomWorld {
    /// Builds the colliders of the room's walls and obstacles.
    pub fn new(room: &Room) -> Self {
        let mut world = PhysicsWorld::new();
        let [cx, cy] = room.centre;
        let [hx, hy] = room.half_extent;
        let (t, hz) = (0.5 * WALL_THICKNESS, 0.5 * WALL_HEIGHT);
        let walls = [
            ([cx + hx + t, cy], [t, hy + 2.0 * t]),
            ([cx - hx - t, cy], [t, hy + 2.0 * t]),
            ([cx, cy + hy + t], [hx + 2.0 * t, t]),
            ([cx, cy - hy - t], [hx + 2.0 * t, t]),
        ];
        for ([x, y], [ex, ey]) in walls {
            let wall = ColliderBuilder::cuboid(ex, ey, hz).translation(Vector::new(x, y, hz)).user_data(0);
            world.insert_collider(wall, None);
        }
        for (i, o) in room.obstacles.iter().enumerate() {
            // rapier's cylinders stand along y; turn them upright.
            let co = ColliderBuilder::cylinder(0.5 * o.height, o.radius)
                .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .translation(Vector::new(o.x, o.y, 0.5 * o.height))
                .user_data(1 + i as u128);
            world.insert_collider(co, None);
        }
        // Colliders only enter the query structure on a step (rapier 0.36).
        world.step();
        RoomWorld { world }
    }

    /// First hit of a ray within `max` metres.
    pub fn cast(&self, origin: [f32; 3], dir: [f32; 3], max: f32) -> Option<(RoomBody, f32)> {
        let ray = Ray::new(Vector::from(origin), Vector::from(dir));
        let (h, toi) = self.world.cast_ray(&ray, max, true, QueryFilter::default())?;
        let body = match self.world.colliders[h].user_data {
            0 => RoomBody::Wall,
            i => RoomBody::Obstacle(i as usize - 1),
        };
        Some((body, toi))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rays_hit_walls_and_obstacles() {
        let room = Room::default().with_obstacle(Obstacle { x: 1.5, y: 0.0, radius: 0.1, height: 0.5 });
        let w = RoomWorld::new(&room);
        let (b, toi) = w.cast([0.0, 0.0, 0.3], [0.0, 1.0, 0.0], 10.0).unwrap();
        assert_eq!(b, RoomBody::Wall);
        assert!((toi - 2.5).abs() < 1e-4, "{toi}");
        let (b, toi) = w.cast([0.0, 0.0, 0.3], [1.0, 0.0, 0.0], 10.0).unwrap();
        assert_eq!(b, RoomBody::Obstacle(0));
        assert!((toi - 1.4).abs() < 1e-3, "{toi}");
        // Above the obstacle the ray goes on to the wall.
        let (b, _) = w.cast([0.0, 0.0, 0.8], [1.0, 0.0, 0.0], 10.0).unwrap();
        assert_eq!(b, RoomBody::Wall);
        assert!(w.cast([0.0, 0.0, 0.3], [0.0, 1.0, 0.0], 2.0).is_none());
    }
}
