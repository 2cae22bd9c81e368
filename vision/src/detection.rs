//! What a detector reports: a label, a confidence and, when known, a box in pixels.

use serde::{Deserialize, Serialize};

/// An axis-aligned box in pixel coordinates, `x0 <= x1`, `y0 <= y1`, origin top-left.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct BBox {
    /// Left edge, in pixels.
    pub x0: f32,
    /// Top edge, in pixels.
    pub y0: f32,
    /// Right edge, in pixels.
    pub x1: f32,
    /// Bottom edge, in pixels.
    pub y1: f32,
}

impl BBox {
    /// A box from two corners in any order.
    pub fn from_corners(xa: f32, ya: f32, xb: f32, yb: f32) -> Self {
        BBox { x0: xa.min(xb), y0: ya.min(yb), x1: xa.max(xb), y1: ya.max(yb) }
    }
    /// Width in pixels, 0 for an inverted box.
    pub fn width(&self) -> f32 {
        (self.x1 - self.x0).max(0.0)
    }
    /// Height in pixels, 0 for an inverted box.
    pub fn height(&self) -> f32 {
        (self.y1 - self.y0).max(0.0)
    }
    /// Area in square pixels, 0 for an empty or inverted box.
    pub fn area(&self) -> f32 {
        self.width() * self.height()
    }
    /// The box centre `(x, y)` in pixels.
    pub fn center(&self) -> (f32, f32) {
        (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))
    }
    /// Intersection over union; 0 for disjoint or empty boxes.
    pub fn iou(&self, other: &BBox) -> f32 {
        let w = (self.x1.min(other.x1) - self.x0.max(other.x0)).max(0.0);
        let h = (self.y1.min(other.y1) - self.y0.max(other.y0)).max(0.0);
        let inter = w * h;
        let union = self.area() + other.area() - inter;
        if union <= 0.0 {
            0.0
        } else {
            inter / union
        }
    }
}

/// One detected object. `label` is the catalog name of the object (for example `bank_card`),
/// never free text, so the rest of the pipeline can look up its phrase and size.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Catalog name of the detected object, e.g. `bank_card`.
    pub label: String,
    /// Confidence in 0..1; ground truth reports 1, or 0.5 for a deliberate error.
    pub score: f32,
    /// Where the object is in the image, in pixels; `None` when the detector gives no box.
    pub bbox: Option<BBox>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn iou_of_identical_boxes_is_one_and_of_disjoint_zero() {
        let a = BBox::from_corners(0.0, 0.0, 10.0, 10.0);
        let b = BBox::from_corners(20.0, 20.0, 30.0, 30.0);
        assert!((a.iou(&a) - 1.0).abs() < 1e-6);
        assert_eq!(a.iou(&b), 0.0);
        let c = BBox::from_corners(5.0, 0.0, 15.0, 10.0);
        assert!((a.iou(&c) - 50.0 / 150.0).abs() < 1e-6);
    }
}
