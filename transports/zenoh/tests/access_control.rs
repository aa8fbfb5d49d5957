//! `configs/zenoh/secure.json5` on loopback: a router that accepts only
//! mutual-TLS links (client certificates signed by its CA), user/password
//! authentication and access control (default deny). A session over plain
//! TCP, with an untrusted or missing certificate, without or with wrong
//! credentials, or with another user's certificate, cannot connect or cannot
//! write; an authenticated user can put only on the keys its policy allows,
//! everything else is dropped at the router before it reaches the subscriber.
//!
//! The certificates come from `scripts/zenoh-certs.sh` (the script users
//! run), once per test process, into a temporary folder.
//!
//! Denied puts are checked without timing: the publisher sends the denied
//! put first and an allowed one after it on the same session (same link,
//! same priority, so the router handles them in order); once the allowed one
//! has arrived, the denied one would have arrived before it.

use priostack_transport_conformance::wait_until;
use priostack_wire::port::Subscriber;
use priostack_zenoh::ZSubscriber;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use zenoh::Wait;

const COMMAND: &str = "priostack/panda/command";
const STACK: &str = "priostack/panda/stack";
const SKIN: &str = "priostack/panda/skin";
const SENSORS: &str = "priostack/panda/sensors/ring";
const MAX_LEN: usize = 256;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").expect("bind an ephemeral port");
    l.local_addr().expect("local addr").port()
}

fn set(c: &mut zenoh::Config, key: &str, value: &str) {
    c.insert_json5(key, value)
        .unwrap_or_else(|e| panic!("config {key} = {value}: {e}"));
}

fn json_path(p: &Path) -> String {
    format!("{:?}", p.to_str().expect("utf-8 path"))
}

/// Run `scripts/zenoh-certs.sh` into `dir` for `clients`.
fn make_certs(dir: &Path, clients: &[&str]) {
    let mut cmd = std::process::Command::new("bash");
    cmd.arg(repo().join("scripts/zenoh-certs.sh"))
        .arg(dir)
        .arg("--force");
    for c in clients {
        cmd.args(["--client", c]);
    }
    let out = cmd.output().expect("run scripts/zenoh-certs.sh");
    assert!(
        out.status.success(),
        "zenoh-certs.sh failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The TLS material of this test process: the router's CA and certificates
/// for the three users (plus one of a user the router does not know), and a
/// second, unrelated CA with its own `operator` certificate.
struct Certs {
    ours: PathBuf,
    foreign: PathBuf,
}

fn certs() -> &'static Certs {
    static CERTS: OnceLock<Certs> = OnceLock::new();
    CERTS.get_or_init(|| {
        let base = std::env::temp_dir().join(format!("priostack-tls-{}", std::process::id()));
        let ours = base.join("ours");
        let foreign = base.join("foreign");
        make_certs(&ours, &["operator", "skin", "monitor", "intruder"]);
        make_certs(&foreign, &["operator"]);
        Certs { ours, foreign }
    })
}

/// The router of `secure.json5`, listening on `tls/127.0.0.1:port`.
fn secure_router(port: u16) -> zenoh::Session {
    let file = repo().join("configs/zenoh/secure.json5");
    let mut c =
        zenoh::Config::from_file(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    set(
        &mut c,
        "listen/endpoints",
        &format!(r#"["tls/127.0.0.1:{port}"]"#),
    );
    let dict = repo().join("configs/zenoh/credentials.txt");
    set(
        &mut c,
        "transport/auth/usrpwd/dictionary_file",
        &json_path(&dict),
    );
    let dir = &certs().ours;
    for (key, file) in [
        ("root_ca_certificate", "ca.pem"),
        ("listen_certificate", "router.pem"),
        ("listen_private_key", "router-key.pem"),
    ] {
        set(
            &mut c,
            &format!("transport/link/tls/{key}"),
            &json_path(&dir.join(file)),
        );
    }
    zenoh::open(c).wait().expect("open the secure router")
}

/// How a client reaches the router.
#[derive(Clone, Copy)]
enum Link<'a> {
    /// Plain TCP (the router does not listen for it).
    Tcp,
    /// TLS trusting `ca_dir/ca.pem`, presenting `cert_dir/NAME.pem` if given.
    Tls {
        ca_dir: &'a Path,
        cert: Option<(&'a Path, &'a str)>,
    },
}

/// TLS as a user of the router would set it up: its CA, its own certificate.
fn tls(user: &str) -> Link<'_> {
    Link::Tls {
        ca_dir: &certs().ours,
        cert: Some((&certs().ours, user)),
    }
}

/// A client of the router at `port` over `link`, with `user`/`password` if
/// given.
fn client_over(
    port: u16,
    link: Link<'_>,
    creds: Option<(&str, &str)>,
) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", r#""client""#);
    let scheme = match link {
        Link::Tcp => "tcp",
        Link::Tls { .. } => "tls",
    };
    set(
        &mut c,
        "connect/endpoints",
        &format!(r#"["{scheme}/127.0.0.1:{port}"]"#),
    );
    set(&mut c, "scouting/multicast/enabled", "false");
    if let Link::Tls { ca_dir, cert } = link {
        set(
            &mut c,
            "transport/link/tls/root_ca_certificate",
            &json_path(&ca_dir.join("ca.pem")),
        );
        if let Some((dir, name)) = cert {
            // A client presents its certificate only with mTLS enabled.
            set(&mut c, "transport/link/tls/enable_mtls", "true");
            set(
                &mut c,
                "transport/link/tls/connect_certificate",
                &json_path(&dir.join(format!("{name}.pem"))),
            );
            set(
                &mut c,
                "transport/link/tls/connect_private_key",
                &json_path(&dir.join(format!("{name}-key.pem"))),
            );
        }
    }
    if let Some((user, password)) = creds {
        set(&mut c, "transport/auth/usrpwd/user", &format!("{user:?}"));
        set(
            &mut c,
            "transport/auth/usrpwd/password",
            &format!("{password:?}"),
        );
    }
    zenoh::open(c).wait()
}

/// A client over TLS with the user's own certificate.
fn client(port: u16, creds: Option<(&str, &str)>) -> zenoh::Result<zenoh::Session> {
    let user = creds.map_or("operator", |(u, _)| u);
    client_over(port, tls(user), creds)
}

fn put(s: &zenoh::Session, key: &str, v: u8) {
    s.put(key, vec![v; 8])
        .wait()
        .unwrap_or_else(|e| panic!("put {key}: {e}"));
}

struct Subs {
    command: ZSubscriber,
    stack: ZSubscriber,
    skin: ZSubscriber,
}

impl Subs {
    fn on(router: &zenoh::Session) -> Subs {
        let open = |k| ZSubscriber::open(router, k, MAX_LEN).expect("subscriber");
        Subs {
            command: open(COMMAND),
            stack: open(STACK),
            skin: open(SKIN),
        }
    }

    fn received(&self) -> [u64; 3] {
        [
            self.command.stats().received,
            self.stack.stats().received,
            self.skin.stats().received,
        ]
    }
}

/// Put on `key` until the subscriber on the router has it (the client's
/// put leaves only once it knows the router's subscriber).
fn put_until_received(s: &zenoh::Session, key: &str, sub: &ZSubscriber) {
    let before = sub.stats().received;
    assert!(
        wait_until(|| {
            put(s, key, 1);
            sub.stats().received > before
        }),
        "allowed put on {key} never arrived"
    );
}

#[test]
fn sessions_without_valid_credentials_cannot_connect() {
    let port = free_port();
    let router = secure_router(port);
    let subs = Subs::on(&router);

    let none = client(port, None);
    assert!(none.is_err(), "a client without credentials connected");
    let wrong = client(port, Some(("operator", "not-the-password")));
    assert!(wrong.is_err(), "a client with a wrong password connected");
    let unknown = client(port, Some(("intruder", "operator-example-password")));
    assert!(unknown.is_err(), "an unknown user connected");

    // The router still serves an authorised user afterwards.
    let op = client(port, Some(("operator", "operator-example-password"))).expect("operator");
    put_until_received(&op, COMMAND, &subs.command);
    assert_eq!(subs.received()[2], 0, "nothing was put on {SKIN}");
}

#[test]
fn an_authorised_user_puts_commands_and_configuration() {
    let port = free_port();
    let router = secure_router(port);
    let subs = Subs::on(&router);
    let op = client(port, Some(("operator", "operator-example-password"))).expect("operator");
    put_until_received(&op, COMMAND, &subs.command);
    put_until_received(&op, STACK, &subs.stack);

    let skin = client(port, Some(("skin", "skin-example-password"))).expect("skin");
    put_until_received(&skin, SKIN, &subs.skin);
}

#[test]
fn an_authenticated_user_cannot_put_where_its_policy_does_not_allow() {
    let port = free_port();
    let router = secure_router(port);
    let subs = Subs::on(&router);

    // operator: commands yes, sensor data no.
    let op = client(port, Some(("operator", "operator-example-password"))).expect("operator");
    put_until_received(&op, COMMAND, &subs.command);
    for _ in 0..10 {
        put(&op, SKIN, 7);
        put_until_received(&op, COMMAND, &subs.command);
    }
    assert_eq!(subs.skin.stats().received, 0, "operator's sensor put");

    // skin board: sensor data yes, commands and configuration no.
    let skin = client(port, Some(("skin", "skin-example-password"))).expect("skin");
    put_until_received(&skin, SKIN, &subs.skin);
    let [cmd, stack, _] = subs.received();
    for _ in 0..10 {
        put(&skin, COMMAND, 7);
        put(&skin, STACK, 7);
        put_until_received(&skin, SKIN, &subs.skin);
    }
    assert_eq!(subs.command.stats().received, cmd, "skin's command put");
    assert_eq!(subs.stack.stats().received, stack, "skin's stack put");

    // monitor: reads, writes nothing. Its puts go first on its link, then
    // its subscriber declaration; the router handles the link in order, so
    // once skin data reaches the monitor the denied puts were handled.
    let mon = client(port, Some(("monitor", "monitor-example-password"))).expect("monitor");
    let before = subs.received();
    for _ in 0..10 {
        put(&mon, COMMAND, 9);
        put(&mon, STACK, 9);
    }
    let seen = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let s2 = seen.clone();
    let _mon_sub = mon
        .declare_subscriber(SKIN)
        .callback(move |_| {
            s2.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        })
        .wait()
        .expect("monitor subscriber");
    assert!(
        wait_until(|| {
            put(&skin, SKIN, 1);
            seen.load(std::sync::atomic::Ordering::Relaxed) > 0
        }),
        "monitor never read skin data"
    );
    let after = subs.received();
    assert_eq!(after[0], before[0], "monitor's command put");
    assert_eq!(after[1], before[1], "monitor's stack put");
}

#[test]
fn only_mutual_tls_with_the_routers_ca_connects() {
    let port = free_port();
    let router = secure_router(port);
    let subs = Subs::on(&router);
    let op = Some(("operator", "operator-example-password"));
    let c = certs();

    assert!(
        client_over(port, Link::Tcp, op).is_err(),
        "a plain TCP client connected to the TLS router"
    );
    let untrusted_router = Link::Tls {
        ca_dir: &c.foreign,
        cert: Some((&c.foreign, "operator")),
    };
    assert!(
        client_over(port, untrusted_router, op).is_err(),
        "a client trusting another CA accepted the router's certificate"
    );
    let no_cert = Link::Tls {
        ca_dir: &c.ours,
        cert: None,
    };
    assert!(
        client_over(port, no_cert, op).is_err(),
        "a client without a certificate connected (mutual TLS is required)"
    );
    let foreign_cert = Link::Tls {
        ca_dir: &c.ours,
        cert: Some((&c.foreign, "operator")),
    };
    assert!(
        client_over(port, foreign_cert, op).is_err(),
        "a client certificate signed by another CA was accepted"
    );

    let ok = client_over(port, tls("operator"), op).expect("operator over mutual TLS");
    put_until_received(&ok, COMMAND, &subs.command);
}

#[test]
fn a_password_with_another_users_certificate_grants_nothing() {
    let port = free_port();
    let router = secure_router(port);
    let subs = Subs::on(&router);

    // The skin board's certificate with the operator's password: the ACL
    // subjects bind each user name to its certificate's common name.
    let stolen = client_over(
        port,
        tls("skin"),
        Some(("operator", "operator-example-password")),
    );
    // A certificate the CA signed for a name no subject has, with a valid
    // password: authenticated, but no policy applies (default deny).
    let intruder = client_over(
        port,
        tls("intruder"),
        Some(("skin", "skin-example-password")),
    );
    let sensors = ZSubscriber::open(&router, SENSORS, MAX_LEN).expect("subscriber");
    let honest = client(port, Some(("skin", "skin-example-password"))).expect("skin");
    put_until_received(&honest, SKIN, &subs.skin);
    let [cmd, stack, _] = subs.received();
    let mut sent = 0;
    for s in [stolen.ok(), intruder.ok()].into_iter().flatten() {
        for _ in 0..10 {
            put(&s, COMMAND, 7);
            put(&s, STACK, 7);
            put(&s, SENSORS, 7);
            sent += 1;
        }
    }
    // A fully denied session has no allowed message to order a marker
    // after, so absence is observed over a window (no speed is asserted):
    // loopback delivers an allowed put in well under a millisecond.
    std::thread::sleep(std::time::Duration::from_millis(500));
    put_until_received(&honest, SKIN, &subs.skin);
    let [cmd2, stack2, _] = subs.received();
    eprintln!("{sent} denied put rounds from mismatched sessions that connected");
    assert_eq!(
        cmd2, cmd,
        "a command put with a mismatched certificate arrived"
    );
    assert_eq!(
        stack2, stack,
        "a stack put with a mismatched certificate arrived"
    );
    assert_eq!(
        sensors.stats().received,
        0,
        "a sensor put with a mismatched certificate arrived"
    );
    // The key is writable at all: the honest skin board's put arrives.
    put_until_received(&honest, SENSORS, &sensors);
}

/// A stand-in for the controller's `PREFIX/ctl/*` queryable on the router:
/// counts the requests per verb and answers each.
fn ctl_queryable(
    router: &zenoh::Session,
) -> (
    zenoh::query::Queryable<()>,
    std::sync::Arc<std::sync::Mutex<Vec<String>>>,
) {
    let seen = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let s2 = seen.clone();
    let q = router
        .declare_queryable("priostack/panda/ctl/*")
        .callback(move |query| {
            s2.lock()
                .unwrap()
                .push(query.key_expr().as_str().to_owned());
            let _ = query
                .reply(query.key_expr().clone(), "{\"ok\":true}")
                .wait();
        })
        .wait()
        .expect("ctl queryable");
    (q, seen)
}

/// Whether `key` answered `s`'s query (within the router's default timeout).
fn answered(s: &zenoh::Session, key: &str) -> bool {
    let replies = s
        .get(key)
        .timeout(std::time::Duration::from_secs(3))
        .wait()
        .expect("get");
    replies.recv().ok().is_some_and(|r| r.result().is_ok())
}

#[test]
fn only_the_operator_reaches_the_ctl_requests_that_write() {
    let port = free_port();
    let router = secure_router(port);
    let (_q, seen) = ctl_queryable(&router);
    let op = client(port, Some(("operator", "operator-example-password"))).expect("operator");
    let mon = client(port, Some(("monitor", "monitor-example-password"))).expect("monitor");
    let skin = client(port, Some(("skin", "skin-example-password"))).expect("skin");
    assert!(wait_until(|| answered(&op, "priostack/panda/ctl/status")));
    for user in [&mon, &skin] {
        // The denied request first, then an allowed one on the same link:
        // once the allowed one is answered, the denied one was handled.
        for verb in ["swap", "set", "enable", "disable", "stop"] {
            assert!(
                !answered(user, &format!("priostack/panda/ctl/{verb}")),
                "{verb}"
            );
        }
        assert!(answered(user, "priostack/panda/ctl/status"));
    }
    for verb in ["swap", "set", "enable", "disable", "stop"] {
        assert!(
            answered(&op, &format!("priostack/panda/ctl/{verb}")),
            "{verb}"
        );
    }
    let seen = seen.lock().unwrap().clone();
    let writes: Vec<&String> = seen.iter().filter(|k| !k.ends_with("/status")).collect();
    assert_eq!(
        writes.len(),
        5,
        "only the operator's five writes arrived: {seen:?}"
    );
}
