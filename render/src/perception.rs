//! Perception from masks: each object's visible fraction is its pixels in the scene's mask
//! divided by its pixels when it stands alone on the table from the same camera, the pixel
//! twin of `roep_sim`'s ray-cast `ObjectView` (surface samples seen / seen when alone).

use roep_sim::visibility::ObjectView;
use roep_sim::world::Camera;

use crate::error::RenderError;
use crate::renderer::{count_ids, PreparedScene, Renderer};

/// Pixel box `[x0, y0, x1, y1]` (x1, y1 exclusive) of each object's pixels in `mask`.
pub fn mask_boxes(mask: &[u16], width: u32, n_objects: usize) -> Vec<Option<[f32; 4]>> {
    let mut b = vec![[u32::MAX, u32::MAX, 0u32, 0u32]; n_objects];
    let mut any = vec![false; n_objects];
    for (k, &m) in mask.iter().enumerate() {
        if m == 0 || m as usize > n_objects {
            continue;
        }
        let i = m as usize - 1;
        let (x, y) = (k as u32 % width, k as u32 / width);
        let bb = &mut b[i];
        bb[0] = bb[0].min(x);
        bb[1] = bb[1].min(y);
        bb[2] = bb[2].max(x + 1);
        bb[3] = bb[3].max(y + 1);
        any[i] = true;
    }
    b.iter().zip(any).map(|(bb, a)| a.then(|| bb.map(|v| v as f32))).collect()
}

/// Visibility from a mask and each object's alone pixel count: `seen` and `unoccluded` are
/// pixel counts, `bbox` the box around the seen pixels.
pub fn views_from(mask: &[u16], alone: &[u32], width: u32) -> Vec<ObjectView> {
    let n = alone.len();
    let seen = count_ids(mask, n);
    let boxes = mask_boxes(mask, width, n);
    (0..n)
        .map(|i| {
            // Alone, an object can only cover more of the image.
            let unoccluded = alone[i].max(seen[i]);
            let fraction = if unoccluded == 0 { 0.0 } else { seen[i] as f32 / unoccluded as f32 };
            ObjectView { seen: seen[i], unoccluded, fraction, bbox: boxes[i] }
        })
        .collect()
}

/// How every object of `scene` looks from `camera`, from instance masks: its pixels in the
/// scene over its pixels alone, in the same shape as `roep_sim`'s ray-cast `ObjectView`.
pub fn mask_views(renderer: &mut Renderer, scene: &PreparedScene, camera: &Camera) -> Result<Vec<ObjectView>, RenderError> {
    let (frame, alone) = renderer.render_with_alone(scene, camera, false)?;
    Ok(views_from(&frame.mask, &alone, camera.model.width))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_cover_exactly_the_pixels_of_each_id() {
        // 4x3 mask: object 1 at (1,0) and (2,1); object 2 at (3,2); id 9 is out of range.
        let mask = [0, 1, 0, 0, 0, 0, 1, 0, 9, 0, 0, 2];
        let b = mask_boxes(&mask, 4, 3);
        assert_eq!(b[0], Some([1.0, 0.0, 3.0, 2.0]));
        assert_eq!(b[1], Some([3.0, 2.0, 4.0, 3.0]));
        assert_eq!(b[2], None);
    }
}
