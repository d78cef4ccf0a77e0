//! The explorer against a hostile client: concurrent uploads of one text, a
//! full store, bytes that are not UTF-8, foreign `Host` names, the OpenAPI
//! document a generated client reads, the error log, and, on a real socket,
//! slow clients, the connection cap and a bounded shutdown.

use crate::explorer::{call, raw};
use axum::http::StatusCode;
use sap_server::explorer::gridworld::GridworldView;
use sap_server::explorer::store::{Quota, Store};
use sap_server::explorer::world::Limits;
use sap_server::explorer::{Explorer, openapi_doc, router, serve};
use serde_json::{Value, json};
use std::io::{Read as _, Write as _};
use std::net::TcpStream;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The gridworld alone (the quickest world to build), uploads kept under `data`.
fn gridworld(data: &Path, limits: Limits) -> Explorer {
    let exp = sap_models::gridworld::config::GridworldExperiment::default();
    let scorers = sap_models::gridworld::models::Models::load(
        &sap_models::weights::WeightSource::Shipped("gridworld"),
        &exp,
        true,
    )
    .expect("shipped gridworld weights");
    let store = Store::open(data, "gridworld")
        .expect("store")
        .with_quota(limits.uploads);
    let view = GridworldView::new(scorers, Some(store)).expect("gridworld view");
    Explorer::new(vec![Arc::new(view)], limits)
}

fn upload(text: &str, name: &str) -> Option<Value> {
    Some(json!({"world": "gridworld", "name": name, "text": text}))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn concurrent_uploads_of_one_text_are_all_stored() {
    let dir = tempfile::tempdir().expect("tempdir");
    let app = router(Arc::new(gridworld(dir.path(), Limits::default())));
    for round in 0..5 {
        let text = format!("0{round}\n{round}0\n");
        let posts: Vec<_> = (0..20)
            .map(|_| {
                let (app, body) = (app.clone(), upload(&text, "same"));
                tokio::spawn(async move { call(&app, "POST", "/api/levels", body).await })
            })
            .collect();
        for p in posts {
            let (s, v) = p.await.expect("no panic");
            assert_eq!(s, StatusCode::CREATED, "round {round}: {v}");
        }
    }
    let files = std::fs::read_dir(dir.path().join("gridworld"))
        .expect("store")
        .count();
    assert_eq!(files, 5, "one file per text, no temporary left");
}

#[tokio::test]
async fn a_full_store_names_itself_and_keeps_what_it_had() {
    let dir = tempfile::tempdir().expect("tempdir");
    let limits = Limits {
        uploads: Quota {
            max_uploads: 2,
            max_bytes: 1 << 20,
        },
        ..Limits::default()
    };
    let app = router(Arc::new(gridworld(dir.path(), limits.clone())));
    for text in ["01\n10\n", "02\n20\n"] {
        let (s, v) = call(&app, "POST", "/api/levels", upload(text, "")).await;
        assert_eq!(s, StatusCode::CREATED, "{v}");
    }
    let (s, v) = call(&app, "POST", "/api/levels", upload("03\n30\n", "")).await;
    assert_eq!(
        (s, v["code"].as_str()),
        (StatusCode::INSUFFICIENT_STORAGE, Some("store_full")),
        "{v}"
    );
    let (s, _) = call(&app, "POST", "/api/levels", upload("01\n10\n", "")).await;
    assert_eq!(s, StatusCode::CREATED, "a stored text is no new upload");
    let again = router(Arc::new(gridworld(dir.path(), limits)));
    let (_, levels) = call(&again, "GET", "/api/levels", None).await;
    let uploads = levels.as_array().expect("list").iter();
    assert_eq!(uploads.filter(|l| l["source"] == "upload").count(), 2);
}

#[tokio::test]
async fn names_count_characters_and_odd_bytes_get_json() {
    let dir = tempfile::tempdir().expect("tempdir");
    let app = router(Arc::new(gridworld(dir.path(), Limits::default())));
    let name = "é".repeat(41);
    let (s, v) = call(&app, "POST", "/api/levels", upload("01\n10\n", &name)).await;
    assert_eq!(
        s,
        StatusCode::CREATED,
        "41 characters are fewer than 80: {v}"
    );
    assert_eq!(v["name"], name.as_str());
    let (s, v) = call(
        &app,
        "POST",
        "/api/levels",
        upload("02\n20\n", &"é".repeat(81)),
    )
    .await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY, "{v}");
    for uri in [
        "/api/levels/%FF%FE?world=gridworld",
        "/api/levels/%FF/png?world=gridworld",
        "/api/levels/%C3?world=gridworld",
    ] {
        let (s, body, mime) = raw(&app, "GET", uri, None, "").await;
        assert_eq!(s, StatusCode::BAD_REQUEST, "{uri}");
        assert!(mime.starts_with("application/json"), "{uri}: {mime}");
        let v: Value = serde_json::from_slice(&body).expect("JSON");
        assert_eq!(v["code"], "bad_request", "{uri}: {v}");
    }
}

#[tokio::test]
async fn answers_resist_sniffing_framing_and_rebinding() {
    let dir = tempfile::tempdir().expect("tempdir");
    let explorer = gridworld(dir.path(), Limits::default());
    let addr = "127.0.0.1:8080".parse().expect("addr");
    let hosts = sap_server::explorer::allowed_hosts(addr, &["sap.example".into()]);
    let app = router(Arc::new(explorer.with_hosts(hosts)));
    let get = |host: &'static str| {
        let app = app.clone();
        async move {
            let req = axum::http::Request::get("/healthz")
                .header("host", host)
                .body(axum::body::Body::empty())
                .expect("request");
            tower::ServiceExt::oneshot(app, req)
                .await
                .expect("infallible")
        }
    };
    for host in [
        "127.0.0.1:8080",
        "localhost:8080",
        "LOCALHOST",
        "[::1]:8080",
        "sap.example",
    ] {
        let res = get(host).await;
        assert_eq!(res.status(), StatusCode::OK, "{host}");
        let h = res.headers();
        assert_eq!(h["x-content-type-options"], "nosniff");
        assert_eq!(h["x-frame-options"], "DENY");
        let csp = h["content-security-policy"].to_str().expect("ascii");
        assert!(csp.contains("frame-ancestors 'none'"), "{csp}");
        assert!(h.contains_key("x-request-id"));
    }
    for host in [
        "evil.example",
        "evil.example:8080",
        "localhost.evil.example",
        "",
    ] {
        let res = get(host).await;
        assert_eq!(res.status(), StatusCode::MISDIRECTED_REQUEST, "{host:?}");
        assert_eq!(res.headers()["x-content-type-options"], "nosniff");
    }
    // A wildcard address answers any name unless names are given.
    let any = "0.0.0.0:80".parse().expect("addr");
    assert!(sap_server::explorer::allowed_hosts(any, &[]).is_empty());
}

#[test]
fn the_openapi_document_is_one_a_generated_client_can_call() {
    let doc = openapi_doc();
    let mut queries = 0;
    for (path, item) in doc["paths"].as_object().expect("paths") {
        for (method, op) in item.as_object().expect("operations") {
            for p in op["parameters"].as_array().into_iter().flatten() {
                let name = p["name"].as_str().expect("name");
                let inside = p["in"].as_str().expect("in");
                if path.contains(&format!("{{{name}}}")) {
                    assert_eq!(inside, "path", "{method} {path} {name}");
                } else {
                    assert_eq!(inside, "query", "{method} {path} {name}");
                    queries += 1;
                }
            }
            let responses = op["responses"].as_object().expect("responses");
            let mut needed = vec!["400", "421", "500", "503"];
            if op.get("parameters").is_some() {
                needed.push("404");
            }
            if method == "post" {
                needed.extend(["413", "415", "422"]);
            }
            for status in needed {
                assert!(responses.contains_key(status), "{method} {path}: {status}");
            }
        }
    }
    assert!(queries >= 6, "world, object and model are query parameters");
    // An upload's answer links to operations that exist.
    let ids: Vec<&str> = doc["paths"]
        .as_object()
        .expect("paths")
        .values()
        .flat_map(|i| i.as_object().expect("operations").values())
        .filter_map(|op| op["operationId"].as_str())
        .collect();
    let links = doc["paths"]["/api/levels"]["post"]["responses"]["201"]["links"]
        .as_object()
        .expect("links");
    assert!(links.len() >= 2);
    for link in links.values() {
        let to = link["operationId"].as_str().expect("operationId");
        assert!(ids.contains(&to), "{to} in {ids:?}");
    }
    let regions = &doc["components"]["schemas"]["RegionsRequest"];
    assert!(
        regions.get("allOf").is_none(),
        "one closed object: {regions}"
    );
    for field in ["x", "y", "level", "model"] {
        assert!(
            regions["properties"].get(field).is_some(),
            "{field}: {regions}"
        );
    }
    let world = &doc["paths"]["/api/levels"]["get"]["parameters"][0];
    assert_eq!(
        (world["in"].as_str(), world["required"].as_bool()),
        (Some("query"), Some(false))
    );
}

/// A `tracing` writer into a buffer, to read the log a request leaves.
#[derive(Clone, Default)]
struct Log(Arc<std::sync::Mutex<Vec<u8>>>);

impl std::io::Write for Log {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().expect("log").extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[tokio::test]
async fn every_error_leaves_a_log_line_with_its_request_id() {
    let dir = tempfile::tempdir().expect("tempdir");
    let app = router(Arc::new(gridworld(dir.path(), Limits::default())));
    let log = Log::default();
    let sink = log.clone();
    let subscriber = tracing_subscriber::fmt()
        .with_max_level(tracing::Level::INFO)
        .with_ansi(false)
        .with_writer(move || sink.clone())
        .finish();
    let _guard = tracing::subscriber::set_default(subscriber);
    let req = axum::http::Request::get("/api/levels/nope?world=gridworld")
        .body(axum::body::Body::empty())
        .expect("request");
    let res = tower::ServiceExt::oneshot(app.clone(), req)
        .await
        .expect("infallible");
    let id = res.headers()["x-request-id"]
        .to_str()
        .expect("id")
        .to_string();
    let (s, _) = call(&app, "POST", "/api/levels", upload("0x\n00\n", "bad")).await;
    assert_eq!(s, StatusCode::UNPROCESSABLE_ENTITY);
    let (s, _) = call(&app, "GET", "/healthz", None).await;
    assert_eq!(s, StatusCode::OK);
    let text = String::from_utf8(log.0.lock().expect("log").clone()).expect("UTF-8");
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(
        lines.len(),
        2,
        "one line per error, none for a success: {text}"
    );
    assert!(
        lines[0].contains(&format!("id={id}")) && lines[0].contains("status=404"),
        "{}",
        lines[0]
    );
    assert!(lines[1].contains("invalid_layout"), "{}", lines[1]);
}

/// Reads what the server sends until it closes the connection (or `limit` passes).
fn read_until_closed(s: &mut TcpStream, limit: Duration) -> (String, Duration) {
    let t = Instant::now();
    s.set_read_timeout(Some(limit)).expect("timeout");
    let mut got = vec![];
    let _ = s.read_to_end(&mut got);
    (String::from_utf8_lossy(&got).into_owned(), t.elapsed())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_clients_are_cut_off_and_shutdown_is_bounded() {
    let limits = Limits {
        header_timeout_secs: 1,
        body_timeout_secs: 1,
        drain_secs: 2,
        max_connections: 3,
        ..Limits::default()
    };
    let (addr, stop, server, _dir) = served(limits).await;
    let check = tokio::task::spawn_blocking(move || {
        let connect = || TcpStream::connect(addr).expect("connect");
        // Past the cap, a connection is answered 503 in JSON and closed.
        let held: Vec<TcpStream> = (0..3).map(|_| connect()).collect();
        std::thread::sleep(Duration::from_millis(200));
        let (answer, _) = read_until_closed(&mut connect(), Duration::from_secs(5));
        assert!(answer.starts_with("HTTP/1.1 503"), "{answer}");
        assert!(answer.contains(r#""code":"busy""#), "{answer}");
        drop(held);
        std::thread::sleep(Duration::from_millis(200));
        // Half a head: closed after the header deadline, not held.
        let mut half = connect();
        half.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\n")
            .expect("send");
        let (_, took) = read_until_closed(&mut half, Duration::from_secs(10));
        assert!(took < Duration::from_secs(4), "held {took:?}");
        // Half a body: a JSON 408 after the body deadline.
        let mut slow = connect();
        slow.write_all(
            b"POST /api/levels HTTP/1.1\r\nHost: 127.0.0.1\r\ncontent-type: application/json\r\n\
              content-length: 100\r\n\r\n{\"text\"",
        )
        .expect("send");
        let (answer, took) = read_until_closed(&mut slow, Duration::from_secs(10));
        assert!(took < Duration::from_secs(4), "held {took:?}");
        assert!(answer.starts_with("HTTP/1.1 408"), "{answer}");
        assert!(answer.contains(r#""code":"timeout""#), "{answer}");
        // A whole request still answers.
        let mut ok = connect();
        ok.write_all(b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nconnection: close\r\n\r\n")
            .expect("send");
        let (answer, _) = read_until_closed(&mut ok, Duration::from_secs(5));
        assert!(answer.starts_with("HTTP/1.1 200"), "{answer}");
        // A slow client is connected when shutdown begins.
        let mut slow = connect();
        slow.write_all(b"GET /healthz HTTP/1.1\r\n").expect("send");
        slow
    });
    let _slow = check.await.expect("the checks pass");
    let t = Instant::now();
    stop.send(()).expect("the server listens");
    let done = tokio::time::timeout(Duration::from_secs(10), server).await;
    assert!(
        matches!(done, Ok(Ok(Ok(())))),
        "shutdown ended cleanly within its bound: {done:?}"
    );
    assert!(t.elapsed() < Duration::from_secs(4), "{:?}", t.elapsed());
}

/// A gridworld served on loopback with `limits` (uploads in a scratch folder):
/// its address, what stops it and its task.
async fn served(
    limits: Limits,
) -> (
    std::net::SocketAddr,
    tokio::sync::oneshot::Sender<()>,
    tokio::task::JoinHandle<anyhow::Result<()>>,
    tempfile::TempDir,
) {
    let dir = tempfile::tempdir().expect("tempdir");
    let explorer = gridworld(dir.path(), limits);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .expect("bind");
    let addr = listener.local_addr().expect("addr");
    let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
    let server = tokio::spawn(async move {
        serve(listener, &[], explorer, async {
            let _ = stopped.await;
        })
        .await
    });
    (addr, stop, server, dir)
}

/// Runs the blocking `check` against [`served`] with `limits`.
async fn against(limits: Limits, check: impl FnOnce(std::net::SocketAddr) + Send + 'static) {
    let (addr, stop, server, _dir) = served(limits).await;
    tokio::task::spawn_blocking(move || check(addr))
        .await
        .expect("the checks pass");
    let _ = stop.send(());
    let _ = server.await;
}

/// The status and JSON body of the one answer to `request`, and how long it took.
fn answer_to(addr: std::net::SocketAddr, request: &[u8]) -> (u16, Value, Duration) {
    let mut s = TcpStream::connect(addr).expect("connect");
    s.write_all(request).expect("send");
    let (text, took) = read_until_closed(&mut s, Duration::from_secs(10));
    let status = text
        .get(9..12)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status line: {text:?}"));
    let body = text.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    let v = serde_json::from_str(body).unwrap_or_else(|_| panic!("not JSON: {text:?}"));
    (status, v, took)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn what_hyper_refused_bare_is_answered_in_json() {
    against(Limits::default(), move |addr| {
        let long = format!("GET /{} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", "a".repeat(9000));
        let many: String = (0..80).map(|i| format!("x-h{i}: 1\r\n")).collect();
        let many = format!("GET / HTTP/1.1\r\nHost: 127.0.0.1\r\n{many}\r\n");
        let cases: Vec<(&[u8], u16, &str)> = vec![
            (b"GET /api/\xff HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", 400, "bad_request"),
            (
                b"POST /api/levels HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: 2\r\nContent-Length: 2\r\n\r\n{}",
                400,
                "bad_request",
            ),
            (
                b"POST /api/levels HTTP/1.1\r\nHost: 127.0.0.1\r\nTransfer-Encoding: gzip\r\n\r\n",
                501,
                "unknown_transfer_coding",
            ),
            (
                b"POST /api/levels HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Length: -1\r\n\r\n",
                400,
                "bad_request",
            ),
            (b"GET /healthz HTTP/2.0\r\nHost: 127.0.0.1\r\n\r\n", 505, "http_version"),
            (long.as_bytes(), 414, "uri_too_long"),
            (many.as_bytes(), 431, "headers_too_large"),
            (
                b"GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nHost: evil.example\r\n\r\n",
                400,
                "bad_request",
            ),
        ];
        for (request, status, code) in cases {
            let (got, body, _) = answer_to(addr, request);
            let head = String::from_utf8_lossy(&request[..request.len().min(40)]).into_owned();
            assert_eq!((got, body["code"].as_str()), (status, Some(code)), "{head:?}: {body}");
        }
        // Over the body limit, even asking to continue: 413 at once, no `100 Continue`.
        let mut s = TcpStream::connect(addr).expect("connect");
        s.write_all(
            b"POST /api/levels HTTP/1.1\r\nHost: 127.0.0.1\r\ncontent-type: application/json\r\n\
              Content-Length: 100000000\r\nExpect: 100-continue\r\n\r\n",
        )
        .expect("send");
        let (text, took) = read_until_closed(&mut s, Duration::from_secs(10));
        assert!(text.starts_with("HTTP/1.1 413"), "{text}");
        assert!(!text.contains("100 Continue") && text.contains("payload_too_large"), "{text}");
        assert!(took < Duration::from_secs(2), "{took:?}");
        // A 200 KB name comes back as its first kilobyte.
        let name = "n".repeat(200_000);
        let body = format!(r#"{{"world": "{name}", "name": "x", "text": "x"}}"#);
        let request = format!(
            "POST /api/levels HTTP/1.1\r\nHost: 127.0.0.1\r\ncontent-type: application/json\r\n\
             content-length: {}\r\n\r\n{body}",
            body.len()
        );
        let (status, v, _) = answer_to(addr, request.as_bytes());
        let message = v["message"].as_str().unwrap_or("");
        assert_eq!(status, 404, "{v}");
        assert!(message.len() < 1100 && message.contains("bytes in all"), "{} bytes", message.len());
    })
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_trickled_body_and_a_client_that_never_reads_are_cut() {
    let limits = Limits {
        body_timeout_secs: 1,
        write_timeout_secs: 1,
        ..Limits::default()
    };
    against(limits, move |addr| {
        // One byte every 300 ms resets a per-read timer forever; the whole body has 1 s.
        let mut s = TcpStream::connect(addr).expect("connect");
        s.write_all(
            b"POST /api/levels HTTP/1.1\r\nHost: 127.0.0.1\r\ncontent-type: application/json\r\n\
              content-length: 1000\r\n\r\n",
        )
        .expect("send");
        let t = Instant::now();
        let mut closed = false;
        while t.elapsed() < Duration::from_secs(6) {
            if s.write_all(b" ").is_err() {
                closed = true;
                break;
            }
            std::thread::sleep(Duration::from_millis(300));
            s.set_nonblocking(true).expect("nonblocking");
            let mut probe = [0u8; 512];
            let got = s.read(&mut probe);
            s.set_nonblocking(false).expect("blocking");
            if let Ok(n) = got {
                let text = String::from_utf8_lossy(&probe[..n]).into_owned();
                assert!(text.starts_with("HTTP/1.1 408"), "{text}");
                assert!(text.contains(r#""code":"timeout""#), "{text}");
                closed = true;
                break;
            }
        }
        assert!(closed, "a trickle held the connection {:?}", t.elapsed());
        assert!(t.elapsed() < Duration::from_secs(3), "{:?}", t.elapsed());

        // Hundreds of answers asked for and never read: cut once writes stall.
        let socket = tokio::net::TcpSocket::new_v4().expect("socket");
        socket.set_recv_buffer_size(4096).expect("small buffer");
        let mut s = connect_with(socket, addr);
        let one = b"GET /api/openapi.json HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
        let asks = 400;
        s.write_all(&one.repeat(asks)).expect("send");
        std::thread::sleep(Duration::from_secs(4));
        let (text, _) = read_until_closed(&mut s, Duration::from_secs(20));
        let answered = text.matches("HTTP/1.1 200").count();
        assert!(
            answered < asks,
            "all {asks} answers waited for a client that does not read"
        );
    })
    .await;
}

/// A blocking stream from a socket set up by tokio (for its buffer size).
fn connect_with(socket: tokio::net::TcpSocket, addr: std::net::SocketAddr) -> TcpStream {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let stream = rt.block_on(socket.connect(addr)).expect("connect");
    let std = stream.into_std().expect("std stream");
    std.set_nonblocking(false).expect("blocking");
    std
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_rollout_whose_client_left_frees_its_worker() {
    let limits = Limits {
        rollout_workers: 1,
        rollout_queue_ms: 200,
        ..Limits::default()
    };
    against(limits, move |addr| {
        let rollout = |steps: u32, samples: usize| {
            let body = json!({"world": "gridworld", "level": "train", "method": "sap",
                "seed": 1, "max_steps": steps, "horizon": 16, "samples": samples})
            .to_string();
            format!(
                "POST /api/rollouts HTTP/1.1\r\nHost: 127.0.0.1\r\ncontent-type: application/json\r\n\
                 content-length: {}\r\nconnection: close\r\n\r\n{body}",
                body.len()
            )
        };
        // A rollout that would keep the one worker for over 10 s, asked for
        // and abandoned after 300 ms: the next one finds the worker free.
        let mut gone = TcpStream::connect(addr).expect("connect");
        gone.write_all(rollout(2000, 512).as_bytes()).expect("send");
        std::thread::sleep(Duration::from_millis(300));
        drop(gone);
        std::thread::sleep(Duration::from_millis(700));
        let (status, v, _) = answer_to(addr, rollout(5, 8).as_bytes());
        assert_eq!(status, 200, "the abandoned rollout still held its worker: {v}");
    })
    .await;
}
