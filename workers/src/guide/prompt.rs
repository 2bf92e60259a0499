//! Reading a prompt: the room type and the objects it names ("two nightstands", "a reading lamp").

/// Room types the procedural composer knows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoomType {
    Bedroom,
    LivingRoom,
    DiningRoom,
    Office,
    Kitchen,
}

impl RoomType {
    pub const ALL: [RoomType; 5] = [
        RoomType::Bedroom,
        RoomType::LivingRoom,
        RoomType::DiningRoom,
        RoomType::Office,
        RoomType::Kitchen,
    ];

    pub fn name(self) -> &'static str {
        match self {
            RoomType::Bedroom => "bedroom",
            RoomType::LivingRoom => "living room",
            RoomType::DiningRoom => "dining room",
            RoomType::Office => "office",
            RoomType::Kitchen => "kitchen",
        }
    }
}

/// What a prompt asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct PromptIntent {
    pub room: Option<RoomType>,
    /// (category, count) pairs named in the prompt.
    pub objects: Vec<(&'static str, usize)>,
}

/// Words that name a category of the built-in library, longest first so "floor lamp" wins over
/// "lamp".
const NAMES: &[(&str, &str)] = &[
    ("coffee table", "coffee_table"),
    ("dining table", "dining_table"),
    ("round table", "round_table"),
    ("office chair", "office_chair"),
    ("desk chair", "office_chair"),
    ("dining chair", "dining_chair"),
    ("floor lamp", "floor_lamp"),
    ("table lamp", "table_lamp"),
    ("reading lamp", "table_lamp"),
    ("bedside lamp", "table_lamp"),
    ("desk lamp", "table_lamp"),
    ("pendant", "pendant_lamp"),
    ("chandelier", "pendant_lamp"),
    ("tv stand", "tv_stand"),
    ("television", "television"),
    ("tv", "television"),
    ("nightstand", "nightstand"),
    ("bedside table", "nightstand"),
    ("wardrobe", "wardrobe"),
    ("dresser", "dresser"),
    ("bookshelf", "bookshelf"),
    ("bookcase", "bookshelf"),
    ("shelf", "bookshelf"),
    ("desk", "desk"),
    ("armchair", "armchair"),
    ("stool", "stool"),
    ("sofa", "sofa"),
    ("couch", "sofa"),
    ("bed", "bed"),
    ("cabinet", "kitchen_cabinet"),
    ("fridge", "refrigerator"),
    ("refrigerator", "refrigerator"),
    ("rug", "rug"),
    ("carpet", "rug"),
    ("painting", "picture"),
    ("picture", "picture"),
    ("poster", "picture"),
    ("mirror", "mirror"),
    ("curtain", "curtain"),
    ("plant", "potted_plant"),
    ("vase", "vase"),
    ("book", "book"),
    ("mug", "mug"),
    ("cup", "mug"),
    ("laptop", "laptop"),
    ("cushion", "cushion"),
    ("pillow", "cushion"),
    ("chair", "dining_chair"),
    ("table", "dining_table"),
    ("lamp", "table_lamp"),
];

fn count_word(w: &str) -> Option<usize> {
    Some(match w {
        "a" | "an" | "one" | "single" => 1,
        "two" | "pair" | "couple" => 2,
        "three" => 3,
        "four" => 4,
        "five" => 5,
        "six" => 6,
        "several" | "some" => 3,
        _ => return w.parse().ok().filter(|n: &usize| *n > 0 && *n <= 12),
    })
}

pub fn parse(prompt: &str) -> PromptIntent {
    let text = prompt.to_ascii_lowercase().replace([',', '.', ';', '!', '?'], " ");
    let room = [
        (RoomType::Bedroom, &["bedroom", "bed room"][..]),
        (RoomType::LivingRoom, &["living room", "lounge", "living"][..]),
        (RoomType::DiningRoom, &["dining room", "dining"][..]),
        (RoomType::Office, &["office", "study", "workspace"][..]),
        (RoomType::Kitchen, &["kitchen"][..]),
    ]
    .into_iter()
    .find(|(_, words)| words.iter().any(|w| text.contains(w)))
    .map(|(r, _)| r);
    let words: Vec<&str> = text.split_whitespace().collect();
    let mut objects: Vec<(&'static str, usize)> = Vec::new();
    let mut i = 0;
    while i < words.len() {
        let matched = NAMES.iter().find_map(|(name, cat)| {
            let parts: Vec<&str> = name.split(' ').collect();
            let fits = parts.iter().enumerate().all(|(k, p)| {
                words
                    .get(i + k)
                    .is_some_and(|w| w.trim_end_matches('s') == *p || *w == *p || w.trim_end_matches("es") == *p)
            });
            fits.then_some((parts.len(), *cat))
        });
        match matched {
            Some((len, cat)) => {
                // "dining room" and "living room" name the room, not a table or an object.
                let room_word = words.get(i + len).is_some_and(|w| *w == "room");
                if !room_word {
                    let count = (1..=2)
                        .filter_map(|back| i.checked_sub(back).and_then(|j| count_word(words[j])))
                        .next()
                        .unwrap_or(1);
                    match objects.iter_mut().find(|(c, _)| *c == cat) {
                        Some(e) => e.1 = e.1.max(count),
                        None => objects.push((cat, count)),
                    }
                }
                i += len;
            }
            None => i += 1,
        }
    }
    PromptIntent { room, objects }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_room_and_counted_objects() {
        let p = parse("A cozy bedroom with two nightstands and a reading lamp");
        assert_eq!(p.room, Some(RoomType::Bedroom));
        assert_eq!(p.objects, vec![("nightstand", 2), ("table_lamp", 1)]);
        let p = parse("dining room, 6 dining chairs around a round table");
        assert_eq!(p.room, Some(RoomType::DiningRoom));
        assert!(p.objects.contains(&("dining_chair", 6)) && p.objects.contains(&("round_table", 1)));
        assert!(!p.objects.iter().any(|(c, _)| *c == "dining_table"), "{:?}", p.objects);
        assert_eq!(parse("something nice").room, None);
    }
}
