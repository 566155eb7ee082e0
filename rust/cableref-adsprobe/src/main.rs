//! `cableref-adsprobe`: drives a (simulated) cableref PLC with the `ads` crate, an AMS/ADS
//! client written independently of pyads, and prints what it saw as one JSON object.
//!
//! ```text
//! cableref-adsprobe [--addr 127.0.0.1:48898] [--net-id 127.0.0.1.1.1] [--ams-port 851]
//! ```
//!
//! Everything it knows about the interface comes from the PLC's own symbol and data-type
//! upload (the structures' sizes and member offsets): the handshake (CLAIM, a MOVE_POSE of
//! +5 mm to DONE, RELEASE) is written through those offsets. It also reads the device info
//! and state, handles (case-insensitive, to a structure member), a sum read, lengths refused,
//! cyclic and on-change notifications and their deletion, STOP and RUN, and a wrong net id and
//! AMS port. A failed step is reported in the JSON (`"error"`), not by a panic.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::str::FromStr;
use std::time::{Duration, Instant};

use ads::client::ReadRequest;
use ads::notif::{Attributes, TransmissionMode};
use ads::symbol::{Handle, TypeMap};
use ads::{AdsState, AmsAddr, AmsNetId, Client, Device, Source, Timeouts};

const GVL: &str = "GVL_CableRef";
const CLIENT_ID: u32 = 0x0AD5_0BE5;
const CMD_MOVE_POSE: u16 = 1;
const CMD_CLAIM: u16 = 5;
const CMD_RELEASE: u16 = 6;
const STATE_DONE: u16 = 2;
const STATE_ERROR: u16 = 3;

type Res<T> = Result<T, String>;

/// The JSON object being built: keys in order, values as JSON text.
#[derive(Default)]
struct Report(Vec<(String, String)>);

impl Report {
    fn put(&mut self, key: &str, json: String) {
        self.0.push((key.to_owned(), json));
    }
    fn text(&self) -> String {
        let body: Vec<String> = self
            .0
            .iter()
            .map(|(k, v)| format!("{}: {}", quote(k), v))
            .collect();
        format!("{{{}}}", body.join(", "))
    }
}

fn quote(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

fn obj(items: &[(&str, String)]) -> String {
    let body: Vec<String> = items
        .iter()
        .map(|(k, v)| format!("{}: {}", quote(k), v))
        .collect();
    format!("{{{}}}", body.join(", "))
}

/// The ADS return code of an error (0 for anything that is not an ADS error).
fn code(e: &ads::Error) -> u32 {
    match e {
        ads::Error::Ads(_, _, c) => *c,
        _ => 0,
    }
}

fn err(e: ads::Error) -> String {
    e.to_string()
}

/// A structure's members from the data-type upload: name -> (offset, size).
struct Layout {
    size: usize,
    members: BTreeMap<String, (usize, usize)>,
}

impl Layout {
    fn from_types(types: &TypeMap, name: &str) -> Res<Self> {
        let t = types
            .get(name)
            .ok_or(format!("no type {name} in the upload"))?;
        let mut members = BTreeMap::new();
        for f in &t.fields {
            let off = f.offset.ok_or(format!("{name}.{} has no offset", f.name))?;
            members.insert(f.name.clone(), (off as usize, f.size));
        }
        Ok(Layout {
            size: t.size,
            members,
        })
    }
    fn at(&self, member: &str) -> Res<(usize, usize)> {
        self.members
            .get(member)
            .copied()
            .ok_or(format!("no member {member}"))
    }
    fn u32(&self, buf: &[u8], member: &str) -> Res<u32> {
        let (o, _) = self.at(member)?;
        Ok(u32::from_le_bytes(
            buf[o..o + 4].try_into().expect("4 bytes"),
        ))
    }
    fn u16(&self, buf: &[u8], member: &str) -> Res<u16> {
        let (o, _) = self.at(member)?;
        Ok(u16::from_le_bytes(
            buf[o..o + 2].try_into().expect("2 bytes"),
        ))
    }
    fn f64s(&self, buf: &[u8], member: &str) -> Res<Vec<f64>> {
        let (o, n) = self.at(member)?;
        Ok(buf[o..o + n]
            .chunks(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8")))
            .collect())
    }
    fn put(&self, buf: &mut [u8], member: &str, bytes: &[u8]) -> Res<()> {
        let (o, n) = self.at(member)?;
        if bytes.len() > n {
            return Err(format!("{} bytes into {member} ({n})", bytes.len()));
        }
        buf[o..o + bytes.len()].copy_from_slice(bytes);
        Ok(())
    }
}

/// The interface as the upload describes it, and handles to its symbols.
struct Plc<'c> {
    dev: Device<'c>,
    cmd: Layout,
    st: Layout,
    hb: Layout,
    h_cmd: Handle<'c>,
    h_st: Handle<'c>,
    h_hb: Handle<'c>,
    beat: u32,
}

impl<'c> Plc<'c> {
    fn status(&self) -> Res<Vec<u8>> {
        let mut buf = vec![0; self.st.size];
        self.h_st.read(&mut buf).map_err(err)?;
        Ok(buf)
    }

    fn heartbeat(&mut self) -> Res<()> {
        self.beat = self.beat.wrapping_add(1);
        let mut buf = vec![0; self.hb.size];
        self.hb
            .put(&mut buf, "client_id", &CLIENT_ID.to_le_bytes())?;
        self.hb.put(&mut buf, "count", &self.beat.to_le_bytes())?;
        self.h_hb.write(&buf).map_err(err)
    }

    /// Write one command (head = tail = seq_ack + 1) and wait for its acknowledgement.
    fn command(&mut self, command: u16, pose: Option<(&[f64], f64)>) -> Res<(u32, Vec<u8>)> {
        let st = self.status()?;
        let seq = self.st.u32(&st, "seq_ack")?.wrapping_add(1);
        let mut buf = vec![0; self.cmd.size];
        self.cmd.put(&mut buf, "head", &seq.to_le_bytes())?;
        self.cmd.put(&mut buf, "tail", &seq.to_le_bytes())?;
        self.cmd.put(&mut buf, "command", &command.to_le_bytes())?;
        let n = self.st.u16(&st, "n_cables")?;
        self.cmd.put(&mut buf, "n_cables", &n.to_le_bytes())?;
        self.cmd
            .put(&mut buf, "client_id", &CLIENT_ID.to_le_bytes())?;
        self.cmd.put(&mut buf, "client_name", b"adsprobe")?;
        if let Some((target, duration)) = pose {
            let raw: Vec<u8> = target.iter().flat_map(|v| v.to_le_bytes()).collect();
            self.cmd.put(&mut buf, "target_pose", &raw)?;
            self.cmd
                .put(&mut buf, "duration", &duration.to_le_bytes())?;
        }
        self.h_cmd.write(&buf).map_err(err)?;
        let t0 = Instant::now();
        loop {
            self.heartbeat()?;
            let st = self.status()?;
            if self.st.u32(&st, "seq_ack")? == seq {
                return Ok((seq, st));
            }
            if t0.elapsed() > Duration::from_secs(2) {
                return Err(format!(
                    "command {command} (seq {seq}) not acknowledged in 2 s"
                ));
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

fn args() -> Res<(String, AmsNetId, u16)> {
    let (mut addr, mut net_id, mut port) = (
        "127.0.0.1:48898".to_owned(),
        "127.0.0.1.1.1".to_owned(),
        851,
    );
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let v = it.next().ok_or(format!("{a}: a value is required"))?;
        match a.as_str() {
            "--addr" => addr = v,
            "--net-id" => net_id = v,
            "--ams-port" => port = v.parse().map_err(|_| format!("--ams-port: {v}"))?,
            _ => return Err(format!("unknown option {a}")),
        }
    }
    let id = AmsNetId::from_str(&net_id).map_err(|_| format!("--net-id: {net_id}"))?;
    Ok((addr, id, port))
}

fn device_checks(
    dev: Device<'_>,
    client: &Client,
    net_id: AmsNetId,
    port: u16,
    r: &mut Report,
) -> Res<()> {
    let info = dev.get_info().map_err(err)?;
    r.put(
        "device_info",
        obj(&[
            ("name", quote(&info.name)),
            ("major", info.major.to_string()),
            ("minor", info.minor.to_string()),
            ("build", info.version.to_string()),
        ]),
    );
    let (state, _) = dev.get_state().map_err(err)?;
    r.put("state", quote(&format!("{state:?}")));
    let [a, b, c, d, e, f] = net_id.0;
    let wrong_id = AmsNetId::new(a, b, c, d.wrapping_add(1), e, f);
    let wrong = client.device(AmsAddr::new(wrong_id, port)).get_state();
    r.put(
        "wrong_net_id",
        wrong.err().map_or(0, |e| code(&e)).to_string(),
    );
    let local = AmsNetId::new(127, 0, 0, 1, 1, 1);
    if net_id != local {
        let wrong = client.device(AmsAddr::new(local, port)).get_state();
        r.put(
            "local_net_id",
            wrong.err().map_or(0, |e| code(&e)).to_string(),
        );
    }
    let wrong = client.device(AmsAddr::new(net_id, port + 1)).get_state();
    r.put(
        "wrong_port",
        wrong.err().map_or(0, |e| code(&e)).to_string(),
    );
    Ok(())
}

fn upload(dev: Device<'_>, r: &mut Report) -> Res<TypeMap> {
    let (symbols, types) = ads::symbol::get_symbol_info(dev).map_err(err)?;
    let list: Vec<String> = symbols
        .iter()
        .map(|s| {
            obj(&[
                ("name", quote(&s.name)),
                ("group", s.ix_group.to_string()),
                ("offset", s.ix_offset.to_string()),
                ("size", s.size.to_string()),
                ("type", quote(&s.typ)),
                ("base_type", s.base_type.to_string()),
            ])
        })
        .collect();
    r.put("symbols", format!("[{}]", list.join(", ")));
    let mut names: Vec<&String> = types.keys().collect();
    names.sort();
    let names: Vec<String> = names.iter().map(|n| quote(n)).collect();
    r.put("types", format!("[{}]", names.join(", ")));
    Ok(types)
}

/// Handles by other spellings, a sum read of one value three ways, lengths refused.
fn handle_checks(plc: &Plc<'_>, hb_offset: u32, r: &mut Report) -> Res<()> {
    let dev = plc.dev;
    let member =
        Handle::new(dev, &format!("{}.ststatus.HEARTBEAT", GVL.to_lowercase())).map_err(err)?;
    let mut a = [0u8; 4];
    member.read(&mut a).map_err(err)?;
    std::thread::sleep(Duration::from_millis(30));
    let mut b = [0u8; 4];
    member.read(&mut b).map_err(err)?;
    r.put(
        "member_heartbeat",
        format!("[{}, {}]", u32::from_le_bytes(a), u32::from_le_bytes(b)),
    );
    let mut five = [0u8; 5];
    r.put(
        "read_5_of_4",
        member
            .read(&mut five)
            .err()
            .map_or(0, |e| code(&e))
            .to_string(),
    );
    let nine = [0u8; 9];
    r.put(
        "write_9_of_8",
        plc.h_hb
            .write(&nine)
            .err()
            .map_or(0, |e| code(&e))
            .to_string(),
    );
    let unknown = Handle::new(dev, &format!("{GVL}.nope"));
    r.put(
        "unknown_symbol",
        unknown.err().map_or(0, |e| code(&e)).to_string(),
    );

    let (st_hb, _) = plc.st.at("heartbeat")?;
    let mut full = vec![0u8; plc.st.size];
    let (mut m, mut g) = ([0u8; 4], [0u8; 4]);
    let mut reqs = [
        ReadRequest::new(0xF005, plc.h_st.raw(), &mut full),
        ReadRequest::new(0xF005, member.raw(), &mut m),
        ReadRequest::new(0x4040, hb_offset, &mut g),
    ];
    dev.read_multi(&mut reqs).map_err(err)?;
    let mut values = Vec::new();
    for (i, req) in reqs.iter().enumerate() {
        let data = req.data().map_err(err)?;
        let at = if i == 0 { st_hb } else { 0 };
        values.push(u32::from_le_bytes(data[at..at + 4].try_into().expect("4")).to_string());
    }
    r.put("sum_read_heartbeats", format!("[{}]", values.join(", ")));
    Ok(())
}

fn notification_checks(client: &Client, plc: &Plc<'_>, r: &mut Report) -> Res<()> {
    let dev = plc.dev;
    let rx = client.get_notification_channel();
    let member = Handle::new(dev, &format!("{GVL}.stStatus.heartbeat")).map_err(err)?;
    let cyclic = Attributes::new(
        4,
        TransmissionMode::ServerCycle,
        Duration::ZERO,
        Duration::from_millis(10),
    );
    let h = dev
        .add_notification(0xF005, member.raw(), &cyclic)
        .map_err(err)?;
    let mut values = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(300) {
        if let Ok(n) = rx.recv_timeout(Duration::from_millis(20)) {
            for s in n.samples().filter(|s| s.handle == h) {
                values.push(u32::from_le_bytes(
                    s.data.try_into().map_err(|_| "size".to_owned())?,
                ));
            }
        }
    }
    dev.delete_notification(h).map_err(err)?;
    std::thread::sleep(Duration::from_millis(50));
    while rx.try_recv().is_ok() {}
    std::thread::sleep(Duration::from_millis(150));
    let after = rx.try_iter().count();
    let increasing = values.windows(2).all(|w| w[1] > w[0]);
    r.put(
        "notification_cyclic",
        obj(&[
            ("count", values.len().to_string()),
            ("increasing", increasing.to_string()),
            ("after_delete", after.to_string()),
        ]),
    );
    let version = Handle::new(dev, &format!("{GVL}.nInterfaceVersion")).map_err(err)?;
    let on_change = Attributes::new(
        4,
        TransmissionMode::ServerOnChange,
        Duration::ZERO,
        Duration::from_millis(1),
    );
    let h = dev
        .add_notification(0xF005, version.raw(), &on_change)
        .map_err(err)?;
    std::thread::sleep(Duration::from_millis(200));
    let got: Vec<u32> = rx
        .try_iter()
        .flat_map(|n| {
            n.samples()
                .filter(|s| s.handle == h)
                .map(|s| u32::from_le_bytes(s.data.try_into().unwrap_or([0; 4])))
                .collect::<Vec<_>>()
        })
        .collect();
    dev.delete_notification(h).map_err(err)?;
    r.put("notification_on_change", format!("{got:?}"));
    let bad = dev.delete_notification(h);
    r.put(
        "delete_twice",
        bad.err().map_or(0, |e| code(&e)).to_string(),
    );
    Ok(())
}

fn handshake(plc: &mut Plc<'_>, r: &mut Report) -> Res<()> {
    let t0 = Instant::now();
    let (_, st) = plc.command(CMD_CLAIM, None)?;
    r.put(
        "claim",
        obj(&[
            ("ack_result", plc.st.u32(&st, "ack_result")?.to_string()),
            (
                "owner_id_is_ours",
                (plc.st.u32(&st, "owner_id")? == CLIENT_ID).to_string(),
            ),
            ("ms", format!("{:.1}", t0.elapsed().as_secs_f64() * 1e3)),
        ]),
    );
    let start = plc.st.f64s(&st, "pose")?;
    let mut target = start.clone();
    target[0] += 0.005;
    let (_, st) = plc.command(CMD_MOVE_POSE, Some((&target, 0.5)))?;
    let accepted = plc.st.u32(&st, "ack_result")?;
    let t0 = Instant::now();
    let mut st = st;
    while t0.elapsed() < Duration::from_secs(3) {
        let state = plc.st.u16(&st, "state")?;
        if accepted != 0 || state == STATE_DONE || state == STATE_ERROR {
            break;
        }
        plc.heartbeat()?;
        std::thread::sleep(Duration::from_millis(10));
        st = plc.status()?;
    }
    let end = plc.st.f64s(&st, "pose")?;
    r.put(
        "move",
        obj(&[
            ("ack_result", accepted.to_string()),
            ("state", plc.st.u16(&st, "state")?.to_string()),
            ("error_id", plc.st.u32(&st, "error_id")?.to_string()),
            ("s", format!("{:.3}", t0.elapsed().as_secs_f64())),
            ("ring_read", plc.st.u32(&st, "ring_read")?.to_string()),
            ("total_count", plc.st.u32(&st, "total_count")?.to_string()),
            ("dx_mm", format!("{:.6}", (end[0] - start[0]) * 1e3)),
        ]),
    );
    Ok(())
}

/// STOP: the cycle stands still and the state reads Stop; RUN: it moves again.
fn stop_run(plc: &mut Plc<'_>, r: &mut Report) -> Res<()> {
    let beat = |plc: &Plc<'_>| -> Res<u32> { plc.st.u32(&plc.status()?, "heartbeat") };
    plc.dev.write_control(AdsState::Stop, 0).map_err(err)?;
    let (stopped, _) = plc.dev.get_state().map_err(err)?;
    let a = beat(plc)?;
    std::thread::sleep(Duration::from_millis(50));
    let b = beat(plc)?;
    plc.dev.write_control(AdsState::Run, 0).map_err(err)?;
    let (running, _) = plc.dev.get_state().map_err(err)?;
    std::thread::sleep(Duration::from_millis(50));
    let c = beat(plc)?;
    r.put(
        "stop_run",
        obj(&[
            ("stopped", quote(&format!("{stopped:?}"))),
            ("still", (a == b).to_string()),
            ("running", quote(&format!("{running:?}"))),
            ("moves", (c > b).to_string()),
        ]),
    );
    Ok(())
}

fn run(r: &mut Report) -> Res<()> {
    let (addr, net_id, port) = args()?;
    let client = Client::new(
        addr.as_str(),
        Timeouts::new(Duration::from_secs(2)),
        Source::Auto,
    )
    .map_err(err)?;
    let dev = client.device(AmsAddr::new(net_id, port));
    device_checks(dev, &client, net_id, port, r)?;
    let types = upload(dev, r)?;
    let hb_sym = ads::symbol::get_location(dev, &format!("{GVL}.stStatus")).map_err(err)?;
    let mut plc = Plc {
        dev,
        cmd: Layout::from_types(&types, "ST_CableRefCommand")?,
        st: Layout::from_types(&types, "ST_CableRefStatus")?,
        hb: Layout::from_types(&types, "ST_CableRefHeartbeat")?,
        h_cmd: Handle::new(dev, &format!("{GVL}.stCommand")).map_err(err)?,
        h_st: Handle::new(dev, &format!("{GVL}.stStatus")).map_err(err)?,
        h_hb: Handle::new(dev, &format!("{GVL}.stPcHeartbeat")).map_err(err)?,
        beat: 0,
    };
    r.put("command_size", plc.cmd.size.to_string());
    r.put("status_size", plc.st.size.to_string());
    let hb_offset = hb_sym.1 + plc.st.at("heartbeat")?.0 as u32;
    handle_checks(&plc, hb_offset, r)?;
    notification_checks(&client, &plc, r)?;
    handshake(&mut plc, r)?;
    stop_run(&mut plc, r)?;
    let (_, st) = plc.command(CMD_RELEASE, None)?;
    r.put("release", plc.st.u32(&st, "ack_result")?.to_string());
    Ok(())
}

fn main() {
    let mut r = Report::default();
    let outcome = run(&mut r);
    if let Err(e) = &outcome {
        r.put("error", quote(e));
    }
    println!("{}", r.text());
    std::process::exit(i32::from(outcome.is_err()));
}
