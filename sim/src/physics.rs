//! The scene as rapier colliders: table top, legs, floor and the objects, with the surface
//! samples of each object in world coordinates.

use rapier3d::prelude::*;

use crate::catalog::Catalog;
use crate::geometry::{self, Part, Primitive, SurfacePoint};
use crate::scene::Scene;
use crate::world::{TABLE_HEIGHT, TABLE_RADIUS};

/// Thickness of the table top, metres; its upper face is at `TABLE_HEIGHT`.
pub const TABLE_TOP_THICKNESS: f32 = 0.03;
/// The table stands on four round legs near its rim, the only parts a low LiDAR sees.
pub const TABLE_LEG_COUNT: usize = 4;
/// Radius of each table leg, metres.
pub const TABLE_LEG_RADIUS: f32 = 0.025;
/// Distance of the legs' centres from the table centre, metres.
pub const TABLE_LEG_CIRCLE: f32 = 0.42;
/// Surface samples per object for ray-cast visibility.
pub const SURFACE_SAMPLES: usize = 96;

/// Centres (x, y) of the table's legs.
pub fn table_legs() -> [[f32; 2]; TABLE_LEG_COUNT] {
    let mut legs = [[0.0; 2]; TABLE_LEG_COUNT];
    for (i, leg) in legs.iter_mut().enumerate() {
        let a = std::f32::consts::FRAC_PI_4 + i as f32 * std::f32::consts::FRAC_PI_2;
        *leg = [TABLE_LEG_CIRCLE * a.cos(), TABLE_LEG_CIRCLE * a.sin()];
    }
    legs
}

/// What a collider stands for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Body {
    /// The table: its top or one of its legs.
    Table,
    /// The floor.
    Floor,
    /// Index into the scene's objects.
    Object(usize),
}

/// A scene ready for ray queries.
pub struct SceneWorld {
    world: PhysicsWorld,
    objects: Vec<ColliderHandle>,
    /// Per object: surface samples in world coordinates.
    samples: Vec<Vec<SurfacePoint>>,
}

impl SceneWorld {
    /// Builds the colliders of the table, its legs, the floor and the scene's objects.
    pub fn new(catalog: &Catalog, scene: &Scene) -> Self {
        let mut world = PhysicsWorld::new();
        world.gravity = Vector::new(0.0, 0.0, -9.81);
        let table = ColliderBuilder::cylinder(0.5 * TABLE_TOP_THICKNESS, TABLE_RADIUS)
            .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
            .translation(Vector::new(0.0, 0.0, TABLE_HEIGHT - 0.5 * TABLE_TOP_THICKNESS))
            .user_data(encode(Body::Table));
        world.insert_collider(table, None);
        let leg_h = TABLE_HEIGHT - TABLE_TOP_THICKNESS;
        for [x, y] in table_legs() {
            let leg = ColliderBuilder::cylinder(0.5 * leg_h, TABLE_LEG_RADIUS)
                .rotation(Vector::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0))
                .translation(Vector::new(x, y, 0.5 * leg_h))
                .user_data(encode(Body::Table));
            world.insert_collider(leg, None);
        }
        let floor = ColliderBuilder::cuboid(5.0, 5.0, 0.01).translation(Vector::new(0.0, 0.0, -0.01)).user_data(encode(Body::Floor));
        world.insert_collider(floor, None);

        let mut objects = Vec::with_capacity(scene.objects.len());
        let mut samples = Vec::with_capacity(scene.objects.len());
        for (i, placed) in scene.objects.iter().enumerate() {
            let spec = catalog.get(placed.id);
            let parts = geometry::parts(spec);
            let co = ColliderBuilder::new(object_shape(&parts))
                .position(object_pose(&parts, placed.x, placed.y, placed.yaw))
                .user_data(encode(Body::Object(i)));
            objects.push(world.insert_collider(co, None));
            let to_world = |p: [f32; 3]| geometry::add(geometry::rot_z(p, placed.yaw), [placed.x, placed.y, TABLE_HEIGHT]);
            samples.push(
                geometry::surface_points(&parts, SURFACE_SAMPLES)
                    .into_iter()
                    .map(|s| SurfacePoint { p: to_world(s.p), n: geometry::rot_z(s.n, placed.yaw) })
                    .collect(),
            );
        }
        // Colliders only enter the query structure on a step (rapier 0.36).
        world.step();
        SceneWorld { world, objects, samples }
    }

    /// Number of objects in the scene.
    pub fn object_count(&self) -> usize {
        self.objects.len()
    }

    pub(crate) fn samples(&self, i: usize) -> &[SurfacePoint] {
        &self.samples[i]
    }

    /// First hit of a ray within `max` metres: what it hit and how far.
    pub fn cast(&self, origin: [f32; 3], dir: [f32; 3], max: f32) -> Option<(Body, f32)> {
        let ray = Ray::new(Vector::from(origin), Vector::from(dir));
        let (h, toi) = self.world.cast_ray(&ray, max, true, QueryFilter::default())?;
        Some((decode(self.world.colliders[h].user_data), toi))
    }

    /// Whether a ray meets object `i`, the table or the floor within `max`, ignoring every
    /// other object: what hides a sample of object `i` when it stands alone on the table.
    pub(crate) fn hits_fixture_or_self(&self, i: usize, origin: [f32; 3], dir: [f32; 3], max: f32) -> bool {
        let ray = Ray::new(Vector::from(origin), Vector::from(dir));
        let keep = |_: ColliderHandle, co: &Collider| match decode(co.user_data) {
            Body::Object(j) => j == i,
            _ => true,
        };
        self.world.cast_ray(&ray, max, true, QueryFilter::default().predicate(&keep)).is_some()
    }
}

fn primitive_shape(p: &Part) -> SharedShape {
    match p.primitive {
        Primitive::Cuboid { half } => SharedShape::cuboid(half[0], half[1], half[2]),
        // rapier's cylinders stand along y; the part's frame turns them to z.
        Primitive::Cylinder { radius, half_height } => SharedShape::cylinder(half_height, radius),
        Primitive::Ball { radius } => SharedShape::ball(radius),
    }
}

/// The part's rotation about x in the object frame (cylinders turned from y to z).
fn part_tilt(p: &Part) -> f32 {
    match p.primitive {
        Primitive::Cylinder { .. } => std::f32::consts::FRAC_PI_2 + p.tilt_x,
        _ => p.tilt_x,
    }
}

/// One primitive stands as itself (ray casts against a bare primitive are several times
/// cheaper than through a compound's tree); several parts form a compound.
fn object_shape(parts: &[Part]) -> SharedShape {
    match parts {
        [one] => primitive_shape(one),
        _ => SharedShape::compound(
            parts.iter().map(|p| (Pose::new(Vector::from(p.centre), Vector::new(part_tilt(p), 0.0, 0.0)), primitive_shape(p))).collect(),
        ),
    }
}

/// The collider's pose for an object placed at (x, y) on the table top with `yaw`.
fn object_pose(parts: &[Part], x: f32, y: f32, yaw: f32) -> Pose {
    let base = Vector::new(x, y, TABLE_HEIGHT);
    match parts {
        [one] => {
            let c = geometry::rot_z(one.centre, yaw);
            let rot = Rotation::from_rotation_z(yaw) * Rotation::from_rotation_x(part_tilt(one));
            Pose::from_parts(base + Vector::from(c), rot)
        }
        _ => Pose::from_parts(base, Rotation::from_rotation_z(yaw)),
    }
}

fn encode(b: Body) -> u128 {
    match b {
        Body::Table => 1,
        Body::Floor => 2,
        Body::Object(i) => 16 + i as u128,
    }
}

fn decode(d: u128) -> Body {
    match d {
        1 => Body::Table,
        2 => Body::Floor,
        i => Body::Object((i - 16) as usize),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::PlacedObject;

    #[test]
    fn rays_hit_the_table_top_and_objects_on_it() {
        let c = Catalog::embedded();
        let scene = Scene { objects: vec![PlacedObject { id: c.by_name("coffee_can").unwrap().id, x: 0.2, y: 0.0, yaw: 0.0 }] };
        let w = SceneWorld::new(c, &scene);
        let (b, toi) = w.cast([0.0, 0.0, 2.0], [0.0, 0.0, -1.0], 10.0).unwrap();
        assert_eq!(b, Body::Table);
        assert!((toi - (2.0 - TABLE_HEIGHT)).abs() < 1e-4);
        let (b, toi) = w.cast([0.2, 0.0, 2.0], [0.0, 0.0, -1.0], 10.0).unwrap();
        assert_eq!(b, Body::Object(0));
        assert!((toi - (2.0 - TABLE_HEIGHT - 0.139)).abs() < 1e-4, "{toi}");
        // Sideways at leg height: a leg, not the (absent) pedestal.
        let [lx, ly] = table_legs()[0];
        let (b, toi) = w.cast([0.0, 0.0, 0.3], [lx / TABLE_LEG_CIRCLE, ly / TABLE_LEG_CIRCLE, 0.0], 5.0).unwrap();
        assert_eq!(b, Body::Table);
        assert!((toi - (TABLE_LEG_CIRCLE - TABLE_LEG_RADIUS)).abs() < 1e-3, "{toi}");
    }
}
