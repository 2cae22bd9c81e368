//! How a frame looks apart from its geometry: light, room colours and object tints, and the
//! seeded domain randomisation of all of them (plus camera jitter). Off by default.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use roep_sim::world::{cross, Camera};

/// Light and colours of one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Look {
    /// Direction towards the (directional) light, world frame; normalised when used.
    pub light_dir: [f32; 3],
    /// Strength of the directional light, multiplying the diffuse shading.
    pub light_intensity: f32,
    /// Ambient light level per RGB channel, added to the directional light's shading.
    pub ambient: [f32; 3],
    /// Clear colour behind everything (only seen through gaps in the room).
    pub background: [f32; 3],
    /// Multipliers of the table's, floor's and walls' colours.
    pub table_tint: [f32; 3],
    /// Per-channel multiplier of the floor's colour.
    pub floor_tint: [f32; 3],
    /// Per-channel multiplier of the walls' colour.
    pub wall_tint: [f32; 3],
    /// Per scene object, in scene order; missing entries are 1.
    pub object_tints: Vec<[f32; 3]>,
}

impl Default for Look {
    fn default() -> Self {
        Look {
            light_dir: [0.35, -0.55, 0.76],
            light_intensity: 0.62,
            ambient: [0.36, 0.36, 0.38],
            background: [0.8, 0.8, 0.82],
            table_tint: [1.0; 3],
            floor_tint: [1.0; 3],
            wall_tint: [1.0; 3],
            object_tints: Vec::new(),
        }
    }
}

/// Ranges of the domain randomisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Randomization {
    /// Light elevation above the horizon, radians.
    pub light_elevation: (f32, f32),
    /// Range (min, max) of the directional light's intensity.
    pub light_intensity: (f32, f32),
    /// Range (min, max) of the ambient light level, the same on every channel up to a small blue shift.
    pub ambient: (f32, f32),
    /// Room colour multipliers per channel.
    pub room_tint: (f32, f32),
    /// Object colour multipliers per channel: 1 plus or minus this.
    pub object_jitter: f32,
    /// Camera position jitter per axis, metres.
    pub camera_shift: f32,
    /// Camera rotation jitter about each axis, radians.
    pub camera_turn: f32,
}

impl Default for Randomization {
    fn default() -> Self {
        Randomization {
            light_elevation: (0.6, 1.45),
            light_intensity: (0.45, 0.8),
            ambient: (0.25, 0.45),
            room_tint: (0.7, 1.2),
            object_jitter: 0.08,
            camera_shift: 0.004,
            camera_turn: 0.4f32.to_radians(),
        }
    }
}

impl Randomization {
    /// A randomised look for a scene of `n_objects`, a pure function of `seed`.
    pub fn look(&self, seed: u64, n_objects: usize) -> Look {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6c6f_6f6b);
        let el = rng.gen_range(self.light_elevation.0..=self.light_elevation.1);
        let az = rng.gen_range(0.0..std::f32::consts::TAU);
        let tint = |rng: &mut ChaCha8Rng| {
            let base = rng.gen_range(self.room_tint.0..=self.room_tint.1);
            [0, 1, 2].map(|_| (base * rng.gen_range(0.9..=1.1f32)).clamp(0.0, 1.5))
        };
        let amb = rng.gen_range(self.ambient.0..=self.ambient.1);
        Look {
            light_dir: [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()],
            light_intensity: rng.gen_range(self.light_intensity.0..=self.light_intensity.1),
            ambient: [amb, amb, amb * rng.gen_range(0.95..=1.08f32)],
            background: [0.8, 0.8, 0.82],
            table_tint: tint(&mut rng),
            floor_tint: tint(&mut rng),
            wall_tint: tint(&mut rng),
            object_tints: (0..n_objects)
                .map(|_| [0, 1, 2].map(|_| 1.0 + rng.gen_range(-self.object_jitter..=self.object_jitter)))
                .collect(),
        }
    }

    /// `camera` moved by a few millimetres and turned by a few tenths of a degree.
    pub fn jitter(&self, camera: &Camera, seed: u64) -> Camera {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6a69_7474);
        let mut c = *camera;
        for k in 0..3 {
            c.eye[k] += rng.gen_range(-self.camera_shift..=self.camera_shift);
        }
        let (yaw, pitch, roll) = (
            rng.gen_range(-self.camera_turn..=self.camera_turn),
            rng.gen_range(-self.camera_turn..=self.camera_turn),
            rng.gen_range(-self.camera_turn..=self.camera_turn),
        );
        // Small rotations about the camera's own up, right and forward axes.
        let rot = |v: [f32; 3], axis: [f32; 3], a: f32| {
            let (s, co) = a.sin_cos();
            let d = v[0] * axis[0] + v[1] * axis[1] + v[2] * axis[2];
            let x = cross(axis, v);
            [0, 1, 2].map(|i| v[i] * co + x[i] * s + axis[i] * d * (1.0 - co))
        };
        let (mut f, mut r, mut u) = (c.forward, c.right, c.up);
        f = rot(f, u, yaw);
        r = rot(r, u, yaw);
        f = rot(f, r, pitch);
        u = rot(u, r, pitch);
        r = rot(r, f, roll);
        u = rot(u, f, roll);
        c.forward = f;
        c.right = r;
        c.up = u;
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use roep_sim::world::{dot, CameraModel, PoseIndex};

    #[test]
    fn randomised_looks_are_seeded_and_vary() {
        let r = Randomization::default();
        assert_eq!(r.look(3, 2), r.look(3, 2));
        assert_ne!(r.look(3, 2), r.look(4, 2));
        assert_eq!(r.look(3, 2).object_tints.len(), 2);
    }

    #[test]
    fn camera_jitter_is_small_and_keeps_the_frame_orthonormal() {
        let r = Randomization::default();
        let c = Camera::of_pose(PoseIndex::new(2), CameraModel::default());
        let j = r.jitter(&c, 9);
        assert_ne!(c, j);
        for k in 0..3 {
            assert!((c.eye[k] - j.eye[k]).abs() <= 0.004 + 1e-6);
        }
        assert!(dot(c.forward, j.forward) > (1.0f32).to_radians().cos());
        assert!(dot(j.forward, j.right).abs() < 1e-5 && dot(j.forward, j.up).abs() < 1e-5 && dot(j.right, j.up).abs() < 1e-5);
    }
}
