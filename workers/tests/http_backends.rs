//! The OpenAI-compatible HTTP client and the `http-images` guide source against a real HTTP
//! server on 127.0.0.1 (a small one in this file, answering what it is told to, as a busy, broken
//! or hostile server would): retries on 503 and 429, errors that name what came back, a picture
//! decoded from `b64_json`, and https with the server's certificate checked.

use std::net::TcpListener;

use imaginarium_tests::http_server::{json, serve, serve_tls, test_ca};
use imaginarium_workers::guide::backends::http::{HttpClient, HttpEndpoint};
use imaginarium_workers::guide::http_images::{HttpImageGuide, HttpImagesConfig};
use imaginarium_workers::guide::models::{ModelPerception, PerceptionConfig};
use imaginarium_workers::guide::prompt::Vocabulary;

/// The error of a post to `endpoint` that must fail.
fn refusal(endpoint: HttpEndpoint) -> String {
    HttpClient::new(endpoint)
        .unwrap()
        .post_json("x", &serde_json::json!({}))
        .unwrap_err()
        .to_string()
}

fn fast(url: &str) -> HttpEndpoint {
    HttpEndpoint {
        backoff_s: 0.01,
        timeout_s: 5.0,
        ..HttpEndpoint::new(url, "test-model")
    }
}

#[test]
fn busy_servers_are_retried_and_broken_answers_are_named() {
    // 503, then 429 with Retry-After, then the answer.
    let server = serve(vec![
        json(503, serde_json::json!({"error": {"message": "overloaded"}})),
        (429, vec![("Retry-After", "0".into())], b"slow down".to_vec()),
        json(200, serde_json::json!({"ok": true})),
    ]);
    // No key in the environment: no Authorization header.
    let endpoint = HttpEndpoint {
        api_key_env: "IMAGINARIUM_TEST_HTTP_KEY_UNSET".into(),
        ..fast(&server.url)
    };
    let client = HttpClient::new(endpoint.clone()).unwrap();
    let answer = client
        .post_json("chat/completions", &serde_json::json!({"q": 1}))
        .unwrap();
    assert_eq!(answer["ok"], true);
    let requests = server.requests();
    assert_eq!(requests.len(), 3);
    assert!(
        requests
            .iter()
            .all(|r| r.path == "/v1/chat/completions" && r.body == r#"{"q":1}"#)
    );
    assert!(!requests[0].headers.to_ascii_lowercase().contains("authorization"));

    // Always 500: given up after the retries, with the server's own message.
    let server = serve(vec![json(
        500,
        serde_json::json!({"error": {"message": "model crashed"}}),
    )]);
    let e = refusal(HttpEndpoint {
        retries: 2,
        ..fast(&server.url)
    });
    assert!(
        e.contains("HTTP 500: model crashed") && e.contains("after 3 tries"),
        "{e}"
    );
    assert_eq!(server.requests().len(), 3);

    // A 401 is not retried; garbage with 200 is named as such; nobody listening is named.
    let server = serve(vec![json(401, serde_json::json!({"error": {"message": "bad key"}}))]);
    let e = refusal(fast(&server.url));
    assert!(e.contains("HTTP 401: bad key"), "{e}");
    assert_eq!(server.requests().len(), 1);
    let server = serve(vec![(200, vec![], b"<html>gateway</html>".to_vec())]);
    let e = refusal(fast(&server.url));
    assert!(e.contains("not JSON") && e.contains("<html>gateway"), "{e}");
    let huge = serve(vec![(200, vec![], vec![b' '; 5000])]);
    let e = refusal(HttpEndpoint {
        max_response_bytes: 1000,
        ..fast(&huge.url)
    });
    assert!(e.contains("over the limit of 1000 bytes"), "{e}");
    let closed = TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap();
    let e = refusal(HttpEndpoint {
        retries: 1,
        ..fast(&format!("http://{closed}/v1"))
    });
    assert!(e.contains(&closed.to_string()) && e.contains("no answer"), "{e}");
    // A server that takes the request and never answers: the timeout, named.
    let hung = serve(vec![]);
    let e = refusal(HttpEndpoint {
        retries: 0,
        timeout_s: 0.5,
        ..fast(&hung.url)
    });
    assert!(e.contains("no answer") && e.to_lowercase().contains("timeout"), "{e}");
    // Only http:// and https:// endpoints.
    let e = HttpClient::new(fast("ftp://api.example.com/v1"))
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("must be an http:// or https:// URL"), "{e}");
}

#[test]
fn https_servers_are_reached_and_their_certificates_checked() {
    let server = serve_tls(vec![json(200, serde_json::json!({"ok": true}))]);
    assert!(server.url.starts_with("https://"));
    // Trusting the server's private CA: the answer.
    let trusting = HttpEndpoint {
        ca_file: Some(test_ca()),
        ..fast(&server.url)
    };
    let answer = HttpClient::new(trusting.clone())
        .unwrap()
        .post_json("chat/completions", &serde_json::json!({"q": 1}))
        .unwrap();
    assert_eq!(answer["ok"], true);
    let requests = server.requests();
    assert_eq!((requests.len(), requests[0].path.as_str()), (1, "/v1/chat/completions"));
    assert_eq!(requests[0].body, r#"{"q":1}"#);
    // With Mozilla's roots, a private CA is no one's: the handshake is refused and nothing sent.
    let e = refusal(HttpEndpoint {
        retries: 0,
        ..fast(&server.url)
    });
    assert!(e.to_lowercase().contains("certificate"), "{e}");
    assert_eq!(server.requests().len(), 1);
    // A CA file that is missing, not PEM, or holds a key, and one given for http://: named.
    let tmp = tempfile::tempdir().unwrap();
    let opened = |ca: std::path::PathBuf, url: &str| {
        HttpClient::new(HttpEndpoint {
            ca_file: Some(ca),
            ..fast(url)
        })
        .err()
        .unwrap()
        .to_string()
    };
    let e = opened(tmp.path().join("missing.pem"), &server.url);
    assert!(e.contains("missing.pem"), "{e}");
    std::fs::write(tmp.path().join("junk.pem"), "not a certificate").unwrap();
    let e = opened(tmp.path().join("junk.pem"), &server.url);
    assert!(e.contains("junk.pem") && e.contains("no PEM certificate"), "{e}");
    let key = test_ca().with_file_name("server.key");
    let e = opened(key, &server.url);
    assert!(e.contains("other than certificates"), "{e}");
    let e = opened(test_ca(), "http://127.0.0.1:1/v1");
    assert!(e.contains("not https://"), "{e}");
}

#[test]
fn the_image_generator_answers_a_picture_and_wrong_answers_are_named() {
    let mut png = Vec::new();
    let img = image::RgbImage::from_fn(32, 32, |x, y| image::Rgb([x as u8 * 8, y as u8 * 8, 77]));
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    use base64::Engine as _;
    let b64 = base64::engine::general_purpose::STANDARD.encode(&png);
    let server = serve(vec![
        json(200, serde_json::json!({"created": 1, "data": [{"b64_json": b64}]})),
        json(200, serde_json::json!({"data": [{"url": "http://elsewhere/x.png"}]})),
        json(200, serde_json::json!({"data": [{"b64_json": "bm90IGFuIGltYWdl"}]})),
        json(200, serde_json::json!({"data": [{"b64_json": b64}]})),
    ]);
    let config = HttpImagesConfig {
        endpoint: fast(&server.url),
        send_seed: true,
        sizes: vec![32, 1024],
    };
    // No perception models: a picture can still be fetched; making a guide of it names what is
    // missing.
    let perception = ModelPerception::with_vocabulary(&PerceptionConfig::default(), Vocabulary::builtin()).unwrap();
    let guide = HttpImageGuide::open(&config, std::sync::Arc::new(perception)).unwrap();
    let picture = guide.picture("a cozy bedroom", 32, 7).unwrap();
    assert_eq!(picture.dimensions(), (32, 32));
    assert_eq!(picture.get_pixel(3, 2).0, [24, 16, 77, 255]);
    let requests = server.requests();
    let body: serde_json::Value = serde_json::from_str(&requests[0].body).unwrap();
    assert_eq!(requests[0].path, "/v1/images/generations");
    assert_eq!(body["prompt"], "a cozy bedroom");
    assert_eq!((body["size"].as_str(), body["seed"].as_u64()), (Some("32x32"), Some(7)));
    assert_eq!(body["response_format"], "b64_json");
    let e = guide.picture("x", 32, 0).unwrap_err().to_string();
    assert!(e.contains("no data[0].b64_json"), "{e}");
    let e = guide.picture("x", 32, 0).unwrap_err().to_string();
    assert!(e.contains("does not decode"), "{e}");
    // The 32×32 picture again, asked for at 1024: the wrong size, named.
    let e = guide.picture("x", 1024, 0).unwrap_err().to_string();
    assert!(e.contains("32×32") && e.contains("1024×1024"), "{e}");
    assert!(guide.picture("x", 100, 0).unwrap_err().to_string().contains("not 100"));
    use imaginarium_workers::guide::GuideSource;
    let e = guide
        .guide(&imaginarium_workers::guide::GuideRequest {
            prompt: String::new(),
            size: 32,
            ..Default::default()
        })
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("needs a prompt"), "{e}");
}

#[test]
fn the_vision_language_model_names_boxes_from_the_catalogs_list_only() {
    use imaginarium_workers::guide::backends::Picture;
    use imaginarium_workers::guide::backends::http_vlm::{HttpVlm, HttpVlmConfig, Unnamed};
    let reply = "```json\n{\"objects\": [{\"id\": 1, \"category\": \"Potted Plant\"}, {\"id\": 2, \"category\": \"none\"}, {\"id\": 3, \"category\": \"spaceship\"}, {\"id\": 9, \"category\": \"sofa\"}]}\n```";
    let server = serve(vec![
        json(
            200,
            serde_json::json!({"choices": [{"message": {"role": "assistant", "content": reply}}]}),
        ),
        json(
            200,
            serde_json::json!({"choices": [{"message": {"content": "I think it is a plant."}}]}),
        ),
        json(200, serde_json::json!({"id": "x"})),
    ]);
    let vlm = HttpVlm::open(&HttpVlmConfig {
        endpoint: fast(&server.url),
        max_boxes: 32,
        relations: false,
    })
    .unwrap();
    let rgba = vec![200u8; 16 * 8 * 4];
    let picture = Picture {
        width: 16,
        height: 8,
        rgba: &rgba,
    };
    let boxes: Vec<Unnamed> = (1..=4)
        .map(|id| Unnamed {
            id,
            bounds: [0.0, 0.0, 4.0 * id as f32, 8.0],
            class: "object".into(),
        })
        .collect();
    let categories = vec!["potted_plant".to_owned(), "sofa".to_owned()];
    let (naming, notes) = vlm.name(&picture, &boxes, &categories).unwrap();
    assert_eq!(naming.get(&1), Some(&Some("potted_plant".to_owned())));
    assert_eq!(naming.get(&2), Some(&None));
    assert!(!naming.contains_key(&3) && !naming.contains_key(&4) && !naming.contains_key(&9));
    let joined = notes.join(" | ");
    assert!(joined.contains("instance 3 'spaceship'"), "{joined}");
    assert!(joined.contains("did not name instance 4"), "{joined}");
    assert!(joined.contains("instance 9, which was not asked"), "{joined}");
    // What went out: the model, the catalog's categories, the boxes, the picture as a PNG.
    let body: serde_json::Value = serde_json::from_str(&server.requests()[0].body).unwrap();
    assert_eq!(body["model"], "test-model");
    let text = body["messages"][1]["content"][0]["text"].as_str().unwrap();
    assert!(
        text.contains("potted_plant, sofa") && text.contains("3: box [0, 0, 12, 8]"),
        "{text}"
    );
    let url = body["messages"][1]["content"][1]["image_url"]["url"].as_str().unwrap();
    use base64::Engine as _;
    let png = base64::engine::general_purpose::STANDARD
        .decode(url.strip_prefix("data:image/png;base64,").unwrap())
        .unwrap();
    assert_eq!(image::load_from_memory(&png).unwrap().width(), 16);
    // Prose instead of JSON, and an answer without choices: named.
    let e = vlm.name(&picture, &boxes, &categories).unwrap_err().to_string();
    assert!(
        e.contains("is not {\"objects\"") && e.contains("I think it is a plant"),
        "{e}"
    );
    let e = vlm.name(&picture, &boxes, &categories).unwrap_err().to_string();
    assert!(e.contains("no choices[0].message.content"), "{e}");
}

#[test]
fn the_vision_language_model_says_how_objects_rest_in_the_closed_set_only() {
    use imaginarium_shared::layout::Relation;
    use imaginarium_workers::guide::RelationHint;
    use imaginarium_workers::guide::backends::Picture;
    use imaginarium_workers::guide::backends::http_vlm::{HttpVlm, HttpVlmConfig, Seen};
    let reply = r#"{"relations": [
        {"id": 2, "relation": "On", "parent": 1},
        {"id": 3, "relation": "wall"},
        {"id": 1, "relation": "floor"},
        {"id": 4, "relation": "levitating"},
        {"id": 4, "relation": "on", "parent": 4},
        {"id": 2, "relation": "floor"},
        {"id": 8, "relation": "floor"}
    ]}"#;
    let server = serve(vec![
        json(200, serde_json::json!({"choices": [{"message": {"content": reply}}]})),
        json(
            200,
            serde_json::json!({"choices": [{"message": {"content": "{\"objects\": []}"}}]}),
        ),
    ]);
    let vlm = HttpVlm::open(&HttpVlmConfig {
        endpoint: fast(&server.url),
        max_boxes: 32,
        relations: true,
    })
    .unwrap();
    assert!(vlm.asks_relations());
    let rgba = vec![90u8; 16 * 8 * 4];
    let picture = Picture {
        width: 16,
        height: 8,
        rgba: &rgba,
    };
    let seen: Vec<Seen> = ["nightstand", "table_lamp", "picture_frame", "vase"]
        .iter()
        .zip(1..)
        .map(|(category, id)| Seen {
            id,
            category: (*category).into(),
            bounds: [id as f32, 0.0, id as f32 + 2.0, 8.0],
        })
        .collect();
    let (hints, notes) = vlm.relations(&picture, &seen).unwrap();
    let hint = |instance, relation, parent| RelationHint {
        instance,
        relation,
        parent,
    };
    assert_eq!(
        hints,
        [
            hint(2, Relation::On, Some(1)),
            hint(3, Relation::Wall, None),
            hint(1, Relation::Floor, None),
        ]
    );
    let joined = notes.join(" | ");
    assert!(joined.contains("instance 4 rests 'levitating'"), "{joined}");
    assert!(
        joined.contains("put instance 4 on instance 4, not another asked object"),
        "{joined}"
    );
    assert!(joined.contains("said instance 2 twice"), "{joined}");
    assert!(joined.contains("instance 8, which was not asked"), "{joined}");
    let body: serde_json::Value = serde_json::from_str(&server.requests()[0].body).unwrap();
    let text = body["messages"][1]["content"][0]["text"].as_str().unwrap();
    assert!(text.contains("2: table lamp in box [2, 0, 4, 8]"), "{text}");
    // An answer of the wrong shape is named, not read as no relations.
    let e = vlm.relations(&picture, &seen).unwrap_err().to_string();
    assert!(e.contains("is not {\"relations\""), "{e}");
}
