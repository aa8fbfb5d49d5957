//! `configs/zenoh/secure.json5` on loopback: a router with user/password
//! authentication and access control (default deny). A session without or
//! with wrong credentials cannot connect; an authenticated user can put only
//! on the keys its policy allows, everything else is dropped at the router
//! before it reaches the subscriber.
//!
//! Denied puts are checked without timing: the publisher sends the denied
//! put first and an allowed one after it on the same session (same link,
//! same priority, so the router handles them in order); once the allowed one
//! has arrived, the denied one would have arrived before it.

use priostack_engine::io::Subscriber;
use priostack_transport_conformance::wait_until;
use priostack_zenoh::ZSubscriber;
use std::path::PathBuf;
use zenoh::Wait;

const COMMAND: &str = "priostack/panda/command";
const STACK: &str = "priostack/panda/stack";
const SKIN: &str = "priostack/panda/skin";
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

/// The router of `secure.json5`, listening on `port`.
fn secure_router(port: u16) -> zenoh::Session {
    let file = repo().join("configs/zenoh/secure.json5");
    let mut c =
        zenoh::Config::from_file(&file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
    set(
        &mut c,
        "listen/endpoints",
        &format!(r#"["tcp/127.0.0.1:{port}"]"#),
    );
    let dict = repo().join("configs/zenoh/credentials.txt");
    set(
        &mut c,
        "transport/auth/usrpwd/dictionary_file",
        &format!("{:?}", dict.to_str().expect("utf-8 path")),
    );
    zenoh::open(c).wait().expect("open the secure router")
}

/// A client of the router at `port`, with `user`/`password` if given.
fn client(port: u16, creds: Option<(&str, &str)>) -> zenoh::Result<zenoh::Session> {
    let mut c = zenoh::Config::default();
    set(&mut c, "mode", r#""client""#);
    set(
        &mut c,
        "connect/endpoints",
        &format!(r#"["tcp/127.0.0.1:{port}"]"#),
    );
    set(&mut c, "scouting/multicast/enabled", "false");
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
