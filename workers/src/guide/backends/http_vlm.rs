//! Labels from a vision-language model over an OpenAI-compatible `/chat/completions` endpoint,
//! for the masks a segmenter found but named in no word of the catalog (an open-vocabulary
//! "object", COCO's "person" on a mannequin, a class-agnostic segmenter's masks): one request per
//! picture, the picture and the numbered boxes in, a JSON object out that names each box's
//! category from the catalog's list (or `none`), checked against that list before it is used.
//!
//! With `relations = true` the model is also asked, once per picture, how each found object rests
//! (on the floor, on or inside another numbered object, on a wall, from the ceiling): the paper's
//! scene-graph question. The answer is checked against the ids and the closed set of relations,
//! and the analysis takes a hint only where the geometry allows it.

use std::collections::{BTreeMap, BTreeSet};

use serde::{Deserialize, Serialize};

use imaginarium_shared::layout::Relation;

use super::Picture;
use super::http::{HttpClient, HttpEndpoint};
use crate::guide::RelationHint;
use crate::{PipelineError, Result};

/// `[perception.labels]` with `backend = "http-vlm"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HttpVlmConfig {
    #[serde(flatten)]
    pub endpoint: HttpEndpoint,
    /// Most boxes asked about in one request; the rest are skipped with the reason.
    #[serde(default = "default_max_boxes")]
    pub max_boxes: usize,
    /// Also ask how the objects rest, as scene-graph hints (one more request per picture).
    #[serde(default)]
    pub relations: bool,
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

/// A found object the model is asked about: its instance id, category and box in picture pixels.
#[derive(Debug, Clone, PartialEq)]
pub struct Seen {
    pub id: u32,
    pub category: String,
    pub bounds: [f32; 4],
}

pub struct HttpVlm {
    client: HttpClient,
    max_boxes: usize,
    relations: bool,
}

#[derive(Deserialize)]
struct RelationsAnswer {
    relations: Vec<Said>,
}

#[derive(Deserialize)]
struct Said {
    id: u32,
    relation: String,
    #[serde(default)]
    parent: Option<u32>,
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
            relations: config.relations,
        })
    }

    /// Whether it is to be asked for scene-graph hints.
    pub fn asks_relations(&self) -> bool {
        self.relations
    }

    /// Asks how `objects` rest; what names an id that was not asked about, a relation outside the
    /// closed set, or an `on` / `inside` without another asked object as its parent comes back in
    /// the notes, not in the hints.
    pub fn relations(&self, picture: &Picture<'_>, objects: &[Seen]) -> Result<(Vec<RelationHint>, Vec<String>)> {
        let asked: Vec<&Seen> = objects.iter().take(self.max_boxes).collect();
        if asked.is_empty() {
            return Ok((Vec::new(), Vec::new()));
        }
        let listed: Vec<String> = asked
            .iter()
            .map(|o| {
                let [x0, y0, x1, y1] = o.bounds.map(|v| v.round() as i64);
                format!(
                    "{}: {} in box [{x0}, {y0}, {x1}, {y1}]",
                    o.id,
                    o.category.replace('_', " ")
                )
            })
            .collect();
        let text = format!(
            "The picture ({}x{} pixels) shows a room. For each numbered object (boxes are x0, y0, x1, y1 in pixels) \
             say what holds it up: \"floor\" (it stands on the floor), \"on\" (it rests on top of another numbered \
             object), \"inside\" (it is inside another numbered object, such as a shelf), \"wall\" (it hangs on or \
             is fixed to a wall) or \"ceiling\" (it hangs from the ceiling).\nObjects:\n{}\nAnswer with JSON only: \
             {{\"relations\": [{{\"id\": <number>, \"relation\": \"floor|on|inside|wall|ceiling\", \"parent\": <number, for on and inside>}}]}}",
            picture.width,
            picture.height,
            listed.join("\n")
        );
        let content = self.ask(picture, text)?;
        let parsed: RelationsAnswer = serde_json::from_str(strip_fences(&content)).map_err(|e| {
            PipelineError::Backend(format!(
                "{}: the model's reply is not {{\"relations\": [{{\"id\", \"relation\", \"parent\"}}]}} ({e}): {}",
                self.describe(),
                content.chars().take(200).collect::<String>()
            ))
        })?;
        let ids: BTreeSet<u32> = asked.iter().map(|o| o.id).collect();
        let mut hints: Vec<RelationHint> = Vec::new();
        let mut notes = Vec::new();
        for said in parsed.relations {
            let relation = match said.relation.trim().to_lowercase().as_str() {
                "floor" => Relation::Floor,
                "on" => Relation::On,
                "inside" | "in" => Relation::Inside,
                "wall" => Relation::Wall,
                "ceiling" => Relation::Ceiling,
                other => {
                    notes.push(format!(
                        "relations: the model said instance {} rests '{other}', no relation of floor, on, inside, wall, ceiling",
                        said.id
                    ));
                    continue;
                }
            };
            let needs_parent = matches!(relation, Relation::On | Relation::Inside);
            if !ids.contains(&said.id) {
                notes.push(format!(
                    "relations: the model spoke of instance {}, which was not asked about",
                    said.id
                ));
            } else if hints.iter().any(|h| h.instance == said.id) {
                notes.push(format!(
                    "relations: the model said instance {} twice; the first kept",
                    said.id
                ));
            } else if needs_parent && !said.parent.is_some_and(|p| p != said.id && ids.contains(&p)) {
                notes.push(format!(
                    "relations: the model put instance {} {} {}, not another asked object",
                    said.id,
                    relation.name(),
                    said.parent.map_or("nothing".to_owned(), |p| format!("instance {p}"))
                ));
            } else {
                hints.push(RelationHint {
                    instance: said.id,
                    relation,
                    parent: if needs_parent { said.parent } else { None },
                });
            }
        }
        Ok((hints, notes))
    }

    /// One chat request with `text` and the picture; the reply's content.
    fn ask(&self, picture: &Picture<'_>, text: String) -> Result<String> {
        let body = self.body(picture, text)?;
        let answer = self.client.post_json("chat/completions", &body)?;
        answer
            .pointer("/choices/0/message/content")
            .and_then(|c| c.as_str())
            .map(str::to_owned)
            .ok_or_else(|| {
                PipelineError::Backend(format!(
                    "{}: the answer has no choices[0].message.content",
                    self.describe()
                ))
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
        let content = self.ask(picture, naming_text(picture, &asked, categories))?;
        let bad = |e: String| PipelineError::Backend(format!("{}: {e}", self.describe()));
        let parsed: Answer = serde_json::from_str(strip_fences(&content)).map_err(|e| {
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

    /// The chat request: `text` and the picture as a PNG data URL, asking for JSON.
    fn body(&self, picture: &Picture<'_>, text: String) -> Result<serde_json::Value> {
        let rgb = picture.rgb()?;
        let mut png = Vec::new();
        rgb.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .map_err(|e| PipelineError::Other(format!("encoding the picture: {e}")))?;
        use base64::Engine as _;
        let data_url = format!(
            "data:image/png;base64,{}",
            base64::engine::general_purpose::STANDARD.encode(&png)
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

/// The naming question: the categories, the numbered boxes, and the answer's shape.
fn naming_text(picture: &Picture<'_>, boxes: &[&Unnamed], categories: &[String]) -> String {
    let listed: Vec<String> = boxes
        .iter()
        .map(|b| {
            let [x0, y0, x1, y1] = b.bounds.map(|v| v.round() as i64);
            format!("{}: box [{x0}, {y0}, {x1}, {y1}] (a detector said '{}')", b.id, b.class)
        })
        .collect();
    format!(
        "The picture ({}x{} pixels) shows a room. For each numbered box (x0, y0, x1, y1 in pixels) name \
         the object it holds with one category from this list, or \"none\" if no category fits: {}.\n\
         Boxes:\n{}\nAnswer with JSON only: {{\"objects\": [{{\"id\": <box number>, \"category\": \"<category>\"}}]}}",
        picture.width,
        picture.height,
        categories.join(", "),
        listed.join("\n")
    )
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
