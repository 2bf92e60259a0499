//! Labels from a vision-language model over an OpenAI-compatible `/chat/completions` endpoint,
//! for the masks a segmenter found but named in no word of the catalog (an open-vocabulary
//! "object", COCO's "person" on a mannequin, a class-agnostic segmenter's masks): one request per
//! picture, the picture and the numbered boxes in, a JSON object out that names each box's
//! category from the catalog's list (or `none`), checked against that list before it is used.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use super::Picture;
use super::http::{HttpClient, HttpEndpoint};
use crate::{PipelineError, Result};

/// `[perception.labels]` with `backend = "http-vlm"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HttpVlmConfig {
    #[serde(flatten)]
    pub endpoint: HttpEndpoint,
    /// Most boxes asked about in one request; the rest are skipped with the reason.
    #[serde(default = "default_max_boxes")]
    pub max_boxes: usize,
}

fn default_max_boxes() -> usize {
    32
}

/// A mask to be named: its instance id, its box in picture pixels, what the segmenter called it.
#[derive(Debug, Clone, PartialEq)]
pub struct Unnamed {
    pub id: u32,
    pub bounds: [f32; 4],
    pub class: String,
}

/// What the model said of each box: a catalog category, or `None` for "no category of the list".
pub type Naming = BTreeMap<u32, Option<String>>;

pub struct HttpVlm {
    client: HttpClient,
    max_boxes: usize,
}

#[derive(Deserialize)]
struct Answer {
    objects: Vec<Named>,
}

#[derive(Deserialize)]
struct Named {
    id: u32,
    category: String,
}

impl HttpVlm {
    pub fn open(config: &HttpVlmConfig) -> Result<HttpVlm> {
        Ok(HttpVlm {
            client: HttpClient::new(config.endpoint.clone())?,
            max_boxes: config.max_boxes.max(1),
        })
    }

    pub fn describe(&self) -> String {
        let e = self.client.endpoint();
        format!("http-vlm {} at {}", e.model, e.base_url)
    }

    /// Asks the model to name `boxes` from `categories`; boxes it leaves out or names outside the
    /// list come back in the notes, not in the naming.
    pub fn name(
        &self,
        picture: &Picture<'_>,
        boxes: &[Unnamed],
        categories: &[String],
    ) -> Result<(Naming, Vec<String>)> {
        let mut notes = Vec::new();
        let asked: Vec<&Unnamed> = boxes.iter().take(self.max_boxes).collect();
        for b in boxes.iter().skip(self.max_boxes) {
            notes.push(format!(
                "labels: instance {} not asked ({} boxes is the limit of one request)",
                b.id, self.max_boxes
            ));
        }
        if asked.is_empty() {
            return Ok((Naming::new(), notes));
        }
        let body = self.request(picture, &asked, categories)?;
        let answer = self.client.post_json("chat/completions", &body)?;
        let bad = |e: String| PipelineError::Backend(format!("{}: {e}", self.describe()));
        let content = answer
            .pointer("/choices/0/message/content")
            .and_then(|c| c.as_str())
            .ok_or_else(|| bad("the answer has no choices[0].message.content".into()))?;
        let parsed: Answer = serde_json::from_str(strip_fences(content)).map_err(|e| {
            bad(format!(
                "the model's reply is not {{\"objects\": [{{\"id\", \"category\"}}]}} ({e}): {}",
                content.chars().take(200).collect::<String>()
            ))
        })?;
        let allowed: BTreeSet<&str> = categories.iter().map(String::as_str).collect();
        let ids: BTreeSet<u32> = asked.iter().map(|b| b.id).collect();
        let mut naming = Naming::new();
        for n in parsed.objects {
            let category = n.category.trim().to_lowercase().replace(' ', "_");
            if !ids.contains(&n.id) {
                notes.push(format!(
                    "labels: the model named instance {}, which was not asked about",
                    n.id
                ));
            } else if category == "none" {
                naming.insert(n.id, None);
            } else if allowed.contains(category.as_str()) {
                naming.insert(n.id, Some(category));
            } else {
                notes.push(format!(
                    "labels: the model called instance {} '{}', no category of the catalog",
                    n.id, n.category
                ));
            }
        }
        for id in ids.iter().filter(|id| !naming.contains_key(id)) {
            if !notes.iter().any(|n| n.contains(&format!("instance {id} "))) {
                notes.push(format!("labels: the model did not name instance {id}"));
            }
        }
        Ok((naming, notes))
    }

    /// The chat request: the categories, the numbered boxes, the picture as a PNG data URL, and
    /// the answer's shape.
    fn request(&self, picture: &Picture<'_>, boxes: &[&Unnamed], categories: &[String]) -> Result<serde_json::Value> {
        let rgb = picture.rgb()?;
        let mut png = Vec::new();
        rgb.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| PipelineError::Other(format!("encoding the picture: {e}")))?;
        use base64::Engine as _;
        let data_url = format!(
            "data:image/png;base64,{}",
            base64::engine::general_purpose::STANDARD.encode(&png)
        );
        let listed: Vec<String> = boxes
            .iter()
            .map(|b| {
                let [x0, y0, x1, y1] = b.bounds.map(|v| v.round() as i64);
                format!("{}: box [{x0}, {y0}, {x1}, {y1}] (a detector said '{}')", b.id, b.class)
            })
            .collect();
        let text = format!(
            "The picture ({}x{} pixels) shows a room. For each numbered box (x0, y0, x1, y1 in pixels) name \
             the object it holds with one category from this list, or \"none\" if no category fits: {}.\n\
             Boxes:\n{}\nAnswer with JSON only: {{\"objects\": [{{\"id\": <box number>, \"category\": \"<category>\"}}]}}",
            picture.width,
            picture.height,
            categories.join(", "),
            listed.join("\n")
        );
        Ok(serde_json::json!({
            "model": self.client.endpoint().model,
            "temperature": 0,
            "response_format": {"type": "json_object"},
            "messages": [
                {"role": "system", "content": "You label objects in pictures of rooms for a 3D layout system. You answer with JSON only."},
                {"role": "user", "content": [
                    {"type": "text", "text": text},
                    {"type": "image_url", "image_url": {"url": data_url}},
                ]},
            ],
        }))
    }
}

/// A reply's JSON without the Markdown code fence some models wrap it in.
fn strip_fences(content: &str) -> &str {
    let t = content.trim();
    let t = t.strip_prefix("```json").or_else(|| t.strip_prefix("```")).unwrap_or(t);
    t.strip_suffix("```").unwrap_or(t).trim()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fenced_replies_are_read_as_their_json() {
        assert_eq!(strip_fences("```json\n{\"objects\": []}\n```"), "{\"objects\": []}");
        assert_eq!(strip_fences("  {\"a\": 1} "), "{\"a\": 1}");
    }
}
