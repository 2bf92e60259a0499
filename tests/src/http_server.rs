//! A small HTTP/1.1 server on 127.0.0.1 for the HTTP backends' tests: it answers each request
//! with the next canned answer (the last again when they run out), or never answers at all, as a
//! busy, broken or hung inference server would, and records what it was sent. [`serve_tls`] is
//! the same server behind TLS, with the certificate of `tests/fixtures/tls` (a private test CA).

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpListener;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};

/// One canned answer: status, extra headers, body.
pub type Answer = (u16, Vec<(&'static str, String)>, Vec<u8>);

/// What a request carried.
#[derive(Debug, Clone)]
pub struct Request {
    pub path: String,
    pub headers: String,
    pub body: String,
}

pub struct Server {
    /// The API root, `http://127.0.0.1:PORT/v1`.
    pub url: String,
    requests: Arc<Mutex<Vec<Request>>>,
}

impl Server {
    /// What the server was sent so far (a copy: holding the lock would stall the server).
    pub fn requests(&self) -> Vec<Request> {
        self.requests.lock().unwrap_or_else(|e| e.into_inner()).clone()
    }
}

/// A JSON answer.
pub fn json(status: u16, body: serde_json::Value) -> Answer {
    (
        status,
        vec![("Content-Type", "application/json".into())],
        body.to_string().into_bytes(),
    )
}

/// Serves `answers` (an empty list: reads each request and never answers).
pub fn serve(answers: Vec<Answer>) -> Server {
    start(answers, None)
}

/// The test CA's certificate (PEM), which the TLS server's certificate chains to.
pub fn test_ca() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/tls/ca.pem")
}

/// [`serve`] over TLS: the API root is `https://127.0.0.1:PORT/v1`, its certificate (for
/// 127.0.0.1 and localhost) signed by [`test_ca`].
pub fn serve_tls(answers: Vec<Answer>) -> Server {
    use rustls::pki_types::pem::PemObject;
    use rustls::pki_types::{CertificateDer, PrivateKeyDer};
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fixtures/tls");
    let chain: Vec<CertificateDer<'static>> = CertificateDer::pem_file_iter(dir.join("server.pem"))
        .and_then(|certs| certs.collect())
        .expect("tests/fixtures/tls/server.pem");
    let key = PrivateKeyDer::from_pem_file(dir.join("server.key")).expect("tests/fixtures/tls/server.key");
    let provider = imaginarium_workers::guide::backends::http::ring_provider();
    let config = rustls::ServerConfig::builder_with_provider(Arc::new(provider))
        .with_safe_default_protocol_versions()
        .expect("TLS 1.2 and 1.3 with ring")
        .with_no_client_auth()
        .with_single_cert(chain, key)
        .expect("the test certificate and its key");
    start(answers, Some(Arc::new(config)))
}

fn start(answers: Vec<Answer>, tls: Option<Arc<rustls::ServerConfig>>) -> Server {
    let listener = TcpListener::bind("127.0.0.1:0").expect("a free port on 127.0.0.1");
    let port = listener.local_addr().expect("bound").port();
    let url = match tls {
        Some(_) => format!("https://127.0.0.1:{port}/v1"),
        None => format!("http://127.0.0.1:{port}/v1"),
    };
    let requests = Arc::new(Mutex::new(Vec::new()));
    let seen = requests.clone();
    std::thread::spawn(move || {
        let mut next = 0;
        let mut hung: Vec<Box<dyn ReadWrite>> = Vec::new();
        for stream in listener.incoming() {
            let Ok(tcp) = stream else { continue };
            let mut stream: Box<dyn ReadWrite> = match &tls {
                Some(config) => {
                    let Ok(connection) = rustls::ServerConnection::new(Arc::clone(config)) else {
                        continue;
                    };
                    Box::new(rustls::StreamOwned::new(connection, tcp))
                }
                None => Box::new(tcp),
            };
            // A client that refused the certificate ends here, with nothing read.
            let Some(request) = read_request(&mut stream) else {
                continue;
            };
            seen.lock().unwrap_or_else(|e| e.into_inner()).push(request);
            let Some((status, extra, body)) = answers.get(next.min(answers.len().saturating_sub(1))) else {
                hung.push(stream);
                continue;
            };
            next += 1;
            let mut head = format!(
                "HTTP/1.1 {status} X\r\nContent-Length: {}\r\nConnection: close\r\n",
                body.len()
            );
            for (k, v) in extra {
                head.push_str(&format!("{k}: {v}\r\n"));
            }
            head.push_str("\r\n");
            let _ = stream.write_all(head.as_bytes());
            let _ = stream.write_all(body);
            let _ = stream.flush();
        }
    });
    Server { url, requests }
}

trait ReadWrite: Read + Write + Send {}
impl<T: Read + Write + Send> ReadWrite for T {}

fn read_request(stream: &mut impl Read) -> Option<Request> {
    // The request ends where its body does and the client then waits, so nothing is read past it.
    let mut reader = BufReader::new(stream);
    let mut line = String::new();
    reader.read_line(&mut line).ok()?;
    let path = line.split_whitespace().nth(1).unwrap_or("").to_owned();
    let (mut headers, mut length) = (String::new(), 0usize);
    loop {
        let mut h = String::new();
        reader.read_line(&mut h).ok()?;
        if h.trim().is_empty() {
            break;
        }
        if let Some(v) = h.to_ascii_lowercase().strip_prefix("content-length:") {
            length = v.trim().parse().ok()?;
        }
        headers.push_str(&h);
    }
    let mut body = vec![0u8; length];
    reader.read_exact(&mut body).ok()?;
    Some(Request {
        path,
        headers,
        body: String::from_utf8_lossy(&body).into_owned(),
    })
}
