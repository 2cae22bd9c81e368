//! Scoring a detector against the renderer's truth: boxes matched at IoU 0.5, precision and
//! recall per class and size category, VOC average precision, and which classes it confuses.
//! `roep detect-eval` renders the images; this module only counts.

use std::collections::BTreeMap;

use roep_sim::catalog::{Category, ObjectId};
use roep_sim::Catalog;
use serde::Serialize;

use crate::detection::BBox;
use crate::trained::Found;

/// Precision and recall of one group of objects.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Rates {
    /// Share of the confident detections that match an object of their class; 1 when there are none.
    pub precision: f64,
    /// Share of the objects (at least half visible) that a confident detection found; 1 when there are none.
    pub recall: f64,
    /// Objects at least half visible.
    pub objects: usize,
    /// Objects at least half visible that a confident detection matched at IoU 0.5.
    pub found: usize,
    /// Confident detections, less those that matched a barely visible object (neither right nor wrong).
    pub detections: usize,
    /// Confident detections that matched no object of their class at IoU 0.5.
    pub wrong: usize,
}

/// Detections of one class labelled as another, at IoU 0.5.
#[derive(Debug, Clone, Serialize)]
pub struct Confusion {
    /// Catalog name of the object that was there.
    pub truth: String,
    /// Catalog name the detector gave it instead.
    pub detected: String,
    /// How many detections made this mistake.
    pub count: usize,
}

/// One class's rates and its average precision at IoU 0.5.
#[derive(Debug, Clone, Serialize)]
pub struct ClassReport {
    #[serde(flatten)]
    /// Precision and recall of the confident detections (at the class's threshold).
    pub rates: Rates,
    /// VOC average precision at IoU 0.5 over every detection down to [`AP_FLOOR`]; 0 when no object was visible enough.
    pub ap50: f64,
}

/// One image's truth and detections.
#[derive(Debug, Clone)]
pub struct Scored {
    /// (object, box, visible fraction) of every object with a visible pixel.
    pub truth: Vec<(ObjectId, BBox, f32)>,
    /// Everything down to [`AP_FLOOR`], with whether it clears its class threshold.
    pub found: Vec<(Found, bool)>,
}

/// Scores below this are not kept for the precision-recall curves.
pub const AP_FLOOR: f32 = 0.05;
/// Overlap a detection needs with an object's box to be that object.
pub const IOU: f32 = 0.5;
/// Recall counts objects at least this visible (the task's visible threshold); a detection of a
/// less visible object is neither right nor wrong (VOC's "difficult").
pub const VISIBLE: f32 = 0.5;

/// Everything the scoring of many images adds up to.
#[derive(Debug, Clone)]
pub struct Tally {
    /// Rates and AP of each catalog class, keyed by catalog name.
    pub per_class: BTreeMap<String, ClassReport>,
    /// Keyed "Large", "Medium", "Small".
    pub per_category: BTreeMap<String, Rates>,
    /// Most frequent first.
    pub confusions: Vec<Confusion>,
    /// Mean AP@0.5 over the classes that appeared.
    pub map50: f64,
}

/// How one detection matched: to an object of its class (`Some(visible enough)`), or not at all.
pub fn match_image(sc: &Scored, confident_only: bool) -> Vec<(usize, Option<(usize, bool)>)> {
    let mut order: Vec<usize> = (0..sc.found.len()).filter(|&i| !confident_only || sc.found[i].1).collect();
    order.sort_by(|&a, &b| sc.found[b].0.score.total_cmp(&sc.found[a].0.score));
    let mut taken = vec![false; sc.truth.len()];
    let mut out = Vec::with_capacity(order.len());
    for i in order {
        let f = &sc.found[i].0;
        let best = sc
            .truth
            .iter()
            .enumerate()
            .filter(|(j, (id, _, _))| !taken[*j] && *id == f.object)
            .map(|(j, (_, b, _))| (j, f.bbox.iou(b)))
            .filter(|(_, iou)| *iou >= IOU)
            .max_by(|a, b| a.1.total_cmp(&b.1));
        match best {
            Some((j, _)) => {
                taken[j] = true;
                out.push((i, Some((j, sc.truth[j].2 >= VISIBLE))));
            }
            None => out.push((i, None)),
        }
    }
    out
}

/// Precision, recall, AP and confusions over `scored`.
pub fn tally(catalog: &Catalog, scored: &[Scored]) -> Tally {
    let n = catalog.len();
    let mut rates = vec![Rates::default(); n];
    let mut curves: Vec<Vec<(f32, bool)>> = vec![Vec::new(); n];
    let mut confusions: BTreeMap<(ObjectId, ObjectId), usize> = BTreeMap::new();
    for sc in scored {
        for (id, _, vf) in &sc.truth {
            if *vf >= VISIBLE {
                rates[id.index()].objects += 1;
            }
        }
        for (i, m) in match_image(sc, true) {
            let f = &sc.found[i].0;
            let r = &mut rates[f.object.index()];
            match m {
                Some((_, true)) => {
                    r.detections += 1;
                    r.found += 1;
                }
                Some((_, false)) => {} // a barely visible object: neither right nor wrong
                None => {
                    r.detections += 1;
                    r.wrong += 1;
                    let other = sc
                        .truth
                        .iter()
                        .filter(|(id, b, _)| *id != f.object && f.bbox.iou(b) >= IOU)
                        .max_by(|a, b| f.bbox.iou(&a.1).total_cmp(&f.bbox.iou(&b.1)));
                    if let Some((truth, _, _)) = other {
                        *confusions.entry((*truth, f.object)).or_default() += 1;
                    }
                }
            }
        }
        for (i, m) in match_image(sc, false) {
            let f = &sc.found[i].0;
            match m {
                Some((_, false)) => {}
                Some((_, true)) => curves[f.object.index()].push((f.score, true)),
                None => curves[f.object.index()].push((f.score, false)),
            }
        }
    }
    let finish = |r: &mut Rates| {
        r.precision = if r.detections == 0 { 1.0 } else { (r.detections - r.wrong) as f64 / r.detections as f64 };
        r.recall = if r.objects == 0 { 1.0 } else { r.found as f64 / r.objects as f64 };
    };
    let mut per_class = BTreeMap::new();
    let mut per_category: BTreeMap<String, Rates> = BTreeMap::new();
    for o in catalog.objects() {
        let mut r = rates[o.id.index()].clone();
        finish(&mut r);
        let ap = average_precision(&mut curves[o.id.index()], r.objects);
        let c = per_category.entry(category_name(o.category)).or_default();
        c.objects += r.objects;
        c.found += r.found;
        c.detections += r.detections;
        c.wrong += r.wrong;
        per_class.insert(o.name.clone(), ClassReport { rates: r, ap50: ap });
    }
    per_category.values_mut().for_each(finish);
    let mut conf: Vec<Confusion> = confusions
        .into_iter()
        .map(|((t, d), count)| Confusion { truth: catalog.get(t).name.clone(), detected: catalog.get(d).name.clone(), count })
        .collect();
    conf.sort_by(|a, b| b.count.cmp(&a.count).then_with(|| a.truth.cmp(&b.truth)));
    let aps: Vec<f64> = per_class.values().filter(|c| c.rates.objects > 0).map(|c| c.ap50).collect();
    let map50 = aps.iter().sum::<f64>() / aps.len().max(1) as f64;
    Tally { per_class, per_category, confusions: conf, map50 }
}

fn category_name(c: Category) -> String {
    let n = c.name();
    let mut s = n[..1].to_uppercase();
    s.push_str(&n[1..]);
    s
}

/// VOC's all-point interpolated average precision of scored detections against `objects`.
pub fn average_precision(scored: &mut [(f32, bool)], objects: usize) -> f64 {
    if objects == 0 {
        return 0.0;
    }
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    let (mut tp, mut points) = (0usize, Vec::with_capacity(scored.len()));
    for (k, (_, ok)) in scored.iter().enumerate() {
        tp += *ok as usize;
        points.push((tp as f64 / objects as f64, tp as f64 / (k + 1) as f64));
    }
    // Precision made monotone from the right, then summed over recall steps.
    for k in (0..points.len().saturating_sub(1)).rev() {
        points[k].1 = points[k].1.max(points[k + 1].1);
    }
    let (mut ap, mut last_recall) = (0.0, 0.0);
    for (r, p) in points {
        if r > last_recall {
            ap += (r - last_recall) * p;
            last_recall = r;
        }
    }
    ap
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn average_precision_follows_voc() {
        // Two objects; detections right, wrong, right: P/R points (0.5,1) (0.5,0.5) (1,0.67).
        let mut s = vec![(0.9, true), (0.8, false), (0.7, true)];
        let ap = average_precision(&mut s, 2);
        assert!((ap - (0.5 * 1.0 + 0.5 * 2.0 / 3.0)).abs() < 1e-9, "{ap}");
        assert_eq!(average_precision(&mut [], 3), 0.0);
        assert_eq!(average_precision(&mut [(0.5, true)], 1), 1.0);
    }
}
