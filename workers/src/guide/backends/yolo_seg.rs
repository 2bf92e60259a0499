//! The output layout of YOLO instance-segmentation exports (Ultralytics YOLOv8 / YOLO11 `-seg`),
//! the de-facto format of ONNX segmenters: `output0` `[1, 4 + C + M, N]` holds for each of N
//! candidates a box (centre x, centre y, width, height in input pixels), C class scores (sigmoid
//! already applied) and M mask coefficients; `output1` `[1, M, h, w]` holds M prototype masks over
//! the input at a lower resolution. A candidate's mask is the sigmoid of its coefficients times
//! the prototypes, upsampled to the input, cropped to its box and thresholded.
//!
//! Decoding alone lives here (no ONNX Runtime): confidence filter, non-maximum suppression per
//! class, masks mapped back through the letterbox to picture pixels.

use super::Detection;
use super::onnx_model::Tensor;

/// How the picture sits in the square model input: picture pixel x lands at `x · scale_x + pad_x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Letterbox {
    /// Input side in pixels.
    pub input: u32,
    pub scale_x: f32,
    pub scale_y: f32,
    pub pad_x: f32,
    pub pad_y: f32,
    /// The picture's size.
    pub width: u32,
    pub height: u32,
}

impl Letterbox {
    /// Ultralytics' letterbox: the picture scaled to fit `input` keeping its aspect, centred, the
    /// rest padded.
    pub fn fit(width: u32, height: u32, input: u32) -> Letterbox {
        let r = (input as f32 / width as f32).min(input as f32 / height as f32);
        let new_w = ((width as f32 * r).round() as u32).clamp(1, input);
        let new_h = ((height as f32 * r).round() as u32).clamp(1, input);
        let pad = |new: u32| ((input - new) as f32 / 2.0 - 0.1).round().max(0.0);
        Letterbox {
            input,
            scale_x: new_w as f32 / width as f32,
            scale_y: new_h as f32 / height as f32,
            pad_x: pad(new_w),
            pad_y: pad(new_h),
            width,
            height,
        }
    }

    /// The picture's own size inside the input.
    pub fn inner(&self) -> (u32, u32) {
        (
            (self.width as f32 * self.scale_x).round() as u32,
            (self.height as f32 * self.scale_y).round() as u32,
        )
    }
}

/// Thresholds of decoding.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodeParams {
    pub confidence: f32,
    pub iou: f32,
    pub mask_threshold: f32,
    pub max_detections: usize,
    /// Suppress overlapping boxes whatever their classes (else only within a class).
    pub class_agnostic: bool,
}

/// One candidate above the confidence threshold, in input pixels.
#[derive(Debug, Clone, PartialEq)]
struct Candidate {
    bounds: [f32; 4],
    class: usize,
    score: f32,
    coefficients: Vec<f32>,
}

/// The detections of one picture, best score first.
pub fn decode(
    output0: &Tensor,
    protos: &Tensor,
    class_names: &[String],
    letterbox: &Letterbox,
    params: &DecodeParams,
) -> Result<Vec<Detection>, String> {
    let &[1, m, ph, pw] = protos.shape.as_slice() else {
        return Err(format!(
            "prototypes have shape {:?}; expected [1, M, h, w]",
            protos.shape
        ));
    };
    if m == 0 || ph == 0 || pw == 0 || protos.data.len() != m * ph * pw {
        return Err(format!("prototypes have shape {:?}", protos.shape));
    }
    let &[1, a, b] = output0.shape.as_slice() else {
        return Err(format!(
            "detections have shape {:?}; expected [1, 4 + classes + {m}, candidates]",
            output0.shape
        ));
    };
    let want = 4 + class_names.len() + m;
    // Channel-first as Ultralytics exports it, or transposed by some converters.
    let (n, channel_first) = if a == want {
        (b, true)
    } else if b == want {
        (a, false)
    } else {
        return Err(format!(
            "detections have shape {:?}; with {} class names and {m} mask coefficients one axis must be {want}",
            output0.shape,
            class_names.len()
        ));
    };
    if output0.data.len() != want * n {
        return Err(format!(
            "detections have {} values for shape {:?}",
            output0.data.len(),
            output0.shape
        ));
    }
    let at = |c: usize, i: usize| {
        if channel_first {
            output0.data[c * n + i]
        } else {
            output0.data[i * want + c]
        }
    };
    let classes = class_names.len();
    let mut candidates: Vec<Candidate> = (0..n)
        .filter_map(|i| {
            let (class, score) = (0..classes)
                .map(|c| (c, at(4 + c, i)))
                .fold((0, f32::NEG_INFINITY), |best, s| if s.1 > best.1 { s } else { best });
            if !(score.is_finite() && score >= params.confidence) {
                return None;
            }
            let [cx, cy, w, h] = [at(0, i), at(1, i), at(2, i), at(3, i)];
            if ![cx, cy, w, h].iter().all(|v| v.is_finite()) || w <= 0.0 || h <= 0.0 {
                return None;
            }
            Some(Candidate {
                bounds: [cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0],
                class,
                score,
                coefficients: (0..m).map(|k| at(4 + classes + k, i)).collect(),
            })
        })
        .collect();
    // Best first; ties by candidate order, so decoding is deterministic.
    candidates.sort_by(|x, y| y.score.total_cmp(&x.score));
    let kept = suppress(candidates, params);
    Ok(kept
        .into_iter()
        .filter_map(|c| mask(&c, protos, m, ph, pw, letterbox, params.mask_threshold, class_names))
        .collect())
}

/// Greedy non-maximum suppression over candidates sorted best first.
fn suppress(candidates: Vec<Candidate>, params: &DecodeParams) -> Vec<Candidate> {
    let mut kept: Vec<Candidate> = Vec::new();
    for c in candidates {
        if kept.len() >= params.max_detections {
            break;
        }
        let overlaps = kept
            .iter()
            .any(|k| (params.class_agnostic || k.class == c.class) && iou(&k.bounds, &c.bounds) > params.iou);
        if !overlaps {
            kept.push(c);
        }
    }
    kept
}

/// Intersection over union of two `[x0, y0, x1, y1]` boxes.
pub fn iou(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    let w = (a[2].min(b[2]) - a[0].max(b[0])).max(0.0);
    let h = (a[3].min(b[3]) - a[1].max(b[1])).max(0.0);
    let inter = w * h;
    let area = |r: &[f32; 4]| (r[2] - r[0]) * (r[3] - r[1]);
    let union = area(a) + area(b) - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// The candidate's mask in picture pixels: its prototype logits sampled bilinearly at each
/// picture pixel's centre, kept inside its box. `None` when no pixel passes.
#[allow(clippy::too_many_arguments)]
fn mask(
    c: &Candidate,
    protos: &Tensor,
    m: usize,
    ph: usize,
    pw: usize,
    lb: &Letterbox,
    threshold: f32,
    class_names: &[String],
) -> Option<Detection> {
    // The box in picture pixels, clipped to the picture.
    let to_picture = |x: f32, y: f32| ((x - lb.pad_x) / lb.scale_x, (y - lb.pad_y) / lb.scale_y);
    let (bx0, by0) = to_picture(c.bounds[0], c.bounds[1]);
    let (bx1, by1) = to_picture(c.bounds[2], c.bounds[3]);
    let (bx0, by0) = (bx0.clamp(0.0, lb.width as f32), by0.clamp(0.0, lb.height as f32));
    let (bx1, by1) = (bx1.clamp(0.0, lb.width as f32), by1.clamp(0.0, lb.height as f32));
    // Pixels whose centres lie in the box.
    let x0 = (bx0 - 0.5).ceil().max(0.0) as u32;
    let y0 = (by0 - 0.5).ceil().max(0.0) as u32;
    let x1 = ((bx1 - 0.5).ceil().max(0.0) as u32).min(lb.width);
    let y1 = ((by1 - 0.5).ceil().max(0.0) as u32).min(lb.height);
    if x1 <= x0 || y1 <= y0 {
        return None;
    }
    // Logits at prototype resolution over the box (one cell of margin for the interpolation).
    let (sx, sy) = (pw as f32 / lb.input as f32, ph as f32 / lb.input as f32);
    let proto_at = |px: f32, py: f32| (px * sx - 0.5, py * sy - 0.5);
    let (qx0, qy0) = proto_at(c.bounds[0], c.bounds[1]);
    let (qx1, qy1) = proto_at(c.bounds[2], c.bounds[3]);
    // Float casts saturate (a box out at infinity stays a number); the margin must too.
    let cell =
        |q: f32, margin: i64, side: usize| ((q as i64).saturating_add(margin)).clamp(0, side as i64 - 1) as usize;
    let (gx0, gy0) = (cell(qx0.floor(), -1, pw), cell(qy0.floor(), -1, ph));
    let (gx1, gy1) = (cell(qx1.ceil(), 1, pw), cell(qy1.ceil(), 1, ph));
    let gw = gx1 - gx0 + 1;
    let mut logits = vec![0f32; gw * (gy1 - gy0 + 1)];
    for (k, &coef) in c.coefficients.iter().enumerate().take(m) {
        if coef == 0.0 {
            continue;
        }
        let plane = &protos.data[k * ph * pw..(k + 1) * ph * pw];
        for gy in gy0..=gy1 {
            let row = &plane[gy * pw + gx0..=gy * pw + gx1];
            let out = &mut logits[(gy - gy0) * gw..(gy - gy0 + 1) * gw];
            for (o, &p) in out.iter_mut().zip(row) {
                *o += coef * p;
            }
        }
    }
    let logit_at = |qx: f32, qy: f32| -> f32 {
        let qx = qx.clamp(gx0 as f32, gx1 as f32);
        let qy = qy.clamp(gy0 as f32, gy1 as f32);
        let (ix, iy) = (qx.floor() as usize, qy.floor() as usize);
        let (fx, fy) = (qx - ix as f32, qy - iy as f32);
        let (ix1, iy1) = ((ix + 1).min(gx1), (iy + 1).min(gy1));
        let g = |x: usize, y: usize| logits[(y - gy0) * gw + (x - gx0)];
        let top = g(ix, iy) * (1.0 - fx) + g(ix1, iy) * fx;
        let bottom = g(ix, iy1) * (1.0 - fx) + g(ix1, iy1) * fx;
        top * (1.0 - fy) + bottom * fy
    };
    let cut = (threshold / (1.0 - threshold)).ln();
    let (w, h) = (x1 - x0, y1 - y0);
    let mut bits = Vec::with_capacity((w * h) as usize);
    for y in y0..y1 {
        for x in x0..x1 {
            let ix = (x as f32 + 0.5) * lb.scale_x + lb.pad_x;
            let iy = (y as f32 + 0.5) * lb.scale_y + lb.pad_y;
            let (qx, qy) = proto_at(ix, iy);
            bits.push(logit_at(qx, qy) > cut);
        }
    }
    bits.iter().any(|&b| b).then(|| Detection {
        class: class_names[c.class].clone(),
        score: c.score,
        bounds: [bx0, by0, bx1, by1],
        window: [x0, y0, w, h],
        mask: bits,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names() -> Vec<String> {
        vec!["chair".into(), "bed".into()]
    }

    fn params() -> DecodeParams {
        DecodeParams {
            confidence: 0.25,
            iou: 0.5,
            mask_threshold: 0.5,
            max_detections: 100,
            class_agnostic: false,
        }
    }

    /// Candidates as rows of `[cx, cy, w, h, score chair, score bed, coef 0, coef 1]`, laid out
    /// channel-first as the export does.
    fn detections(rows: &[[f32; 8]]) -> Tensor {
        let n = rows.len();
        let mut data = vec![0f32; 8 * n];
        for (i, r) in rows.iter().enumerate() {
            for c in 0..8 {
                data[c * n + i] = r[c];
            }
        }
        Tensor {
            shape: vec![1, 8, n],
            data,
        }
    }

    /// Two 4×4 prototypes over a 16×16 input (one cell = 4 input pixels): prototype 0 is +8 on
    /// the left half, prototype 1 is +8 on the top half, −8 elsewhere.
    fn protos() -> Tensor {
        let mut data = vec![-8f32; 2 * 16];
        for y in 0..4 {
            for x in 0..4 {
                if x < 2 {
                    data[y * 4 + x] = 8.0;
                }
                if y < 2 {
                    data[16 + y * 4 + x] = 8.0;
                }
            }
        }
        Tensor {
            shape: vec![1, 2, 4, 4],
            data,
        }
    }

    #[test]
    fn the_letterbox_centres_the_picture_as_ultralytics_pads_it() {
        let lb = Letterbox::fit(640, 480, 640);
        assert_eq!((lb.scale_x, lb.scale_y, lb.pad_x, lb.pad_y), (1.0, 1.0, 0.0, 80.0));
        let lb = Letterbox::fit(1280, 720, 640);
        assert_eq!((lb.inner(), lb.pad_x, lb.pad_y), ((640, 360), 0.0, 140.0));
        let lb = Letterbox::fit(300, 301, 640);
        assert_eq!(lb.inner(), (638, 640));
        assert_eq!(lb.pad_x, 1.0);
    }

    #[test]
    fn low_scores_go_overlaps_of_one_class_are_suppressed_and_masks_follow_the_coefficients() {
        let out = detections(&[
            // A chair on the left half: prototype 0, box over the left half.
            [4.0, 8.0, 8.0, 16.0, 0.9, 0.0, 1.0, 0.0],
            // The same chair again, a little lower scored and shifted: suppressed.
            [4.5, 8.0, 8.0, 16.0, 0.8, 0.0, 1.0, 0.0],
            // A bed over the chair's box: another class, kept (but not by class-agnostic NMS).
            [4.5, 8.0, 8.0, 16.0, 0.0, 0.6, 1.0, 0.0],
            // A bed on the top half: prototype 1, box over the whole input, cropped by the mask.
            [8.0, 8.0, 16.0, 16.0, 0.1, 0.95, 0.0, 1.0],
            // Below the confidence threshold.
            [8.0, 12.0, 16.0, 8.0, 0.2, 0.1, 1.0, 1.0],
        ]);
        let lb = Letterbox::fit(16, 16, 16);
        let found = decode(&out, &protos(), &names(), &lb, &params()).unwrap();
        let summary: Vec<(&str, f32)> = found.iter().map(|d| (d.class.as_str(), d.score)).collect();
        assert_eq!(summary, vec![("bed", 0.95), ("chair", 0.9), ("bed", 0.6)]);
        let bed = &found[0];
        assert_eq!(bed.window, [0, 0, 16, 16]);
        for y in 0..16 {
            for x in 0..16 {
                // Prototype cells are 4 px; the sigmoid crosses 0.5 half-way between centres 2 … 6.
                assert_eq!(bed.covers(x, y), y < 8, "bed at ({x}, {y})");
                assert_eq!(found[1].covers(x, y), x < 8, "chair at ({x}, {y})");
            }
        }
        assert_eq!(found[1].bounds, [0.0, 0.0, 8.0, 16.0]);
        // Class-agnostic suppression removes the bed whose box is the chair's; the other bed's box
        // (the whole input) overlaps the chair's by IoU 0.5 only.
        let agnostic = DecodeParams {
            class_agnostic: true,
            ..params()
        };
        assert_eq!(decode(&out, &protos(), &names(), &lb, &agnostic).unwrap().len(), 2);
    }

    #[test]
    fn masks_come_back_through_the_letterbox_to_picture_pixels() {
        // A 16×8 picture in a 16×16 input sits at rows 4 … 12 (scale 1, pad 4). A bed whose box
        // is the top half of the input covers picture rows 0 … 4.
        let out = detections(&[[8.0, 4.0, 16.0, 8.0, 0.0, 0.9, 0.0, 1.0]]);
        let lb = Letterbox::fit(16, 8, 16);
        assert_eq!((lb.pad_x, lb.pad_y), (0.0, 4.0));
        let found = decode(&out, &protos(), &names(), &lb, &params()).unwrap();
        assert_eq!(found.len(), 1);
        assert_eq!(found[0].bounds, [0.0, 0.0, 16.0, 4.0]);
        for y in 0..8 {
            assert_eq!(found[0].covers(3, y), y < 4, "row {y}");
        }
    }

    #[test]
    fn tensors_of_the_wrong_shape_are_named() {
        let lb = Letterbox::fit(16, 16, 16);
        let out = detections(&[[8.0, 4.0, 16.0, 8.0, 0.0, 0.9, 0.0, 1.0]]);
        let three = vec!["a".to_owned(), "b".to_owned(), "c".to_owned()];
        let e = decode(&out, &protos(), &three, &lb, &params()).unwrap_err();
        assert!(e.contains("3 class names") && e.contains("9"), "{e}");
        let flat = Tensor {
            shape: vec![2, 16],
            data: vec![0.0; 32],
        };
        assert!(
            decode(&out, &flat, &names(), &lb, &params())
                .unwrap_err()
                .contains("[1, M, h, w]")
        );
        let short = Tensor {
            shape: vec![1, 8, 2],
            data: vec![0.0; 8],
        };
        assert!(
            decode(&short, &protos(), &names(), &lb, &params())
                .unwrap_err()
                .contains("values")
        );
        // A transposed export reads the same.
        let t = Tensor {
            shape: vec![1, 1, 8],
            data: out.data.clone(),
        };
        assert_eq!(decode(&t, &protos(), &names(), &lb, &params()).unwrap().len(), 1);
    }
}
