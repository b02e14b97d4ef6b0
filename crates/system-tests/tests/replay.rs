//! `stack-tools replay`: a real-time run's recording re-run through the pure cores with the config it
//! carries gives back every command and every profile bit for bit, through an estimator restart and
//! at 10 kHz; an altered command, a removed state, a changed gain and a cut file are each named.

mod common;

use std::path::Path;
use std::process::Command;

use common::*;
use stack_tools::replay::{self, Recording};

/// `stack-tools replay ARGS`: its exit code and stdout.
fn replay_cli(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(bin_dir().join("stack-tools"))
        .arg("replay")
        .args(args)
        .output()
        .expect("stack-tools runs");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn recording_of(dir: &Path) -> (Vec<u8>, Recording) {
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    let rec = Recording::read(&bytes).unwrap();
    (bytes, rec)
}

/// A run of `args`, ended as it should; its report directory.
fn recorded_run(tag: &str, args: &[&str]) -> (std::path::PathBuf, Run) {
    let (dir, _, run) = recorded_run_and_report(tag, args);
    (dir, run)
}

fn recorded_run_and_report(
    tag: &str,
    args: &[&str],
) -> (std::path::PathBuf, supervisor::report::RunReport, Run) {
    let prefix = unique_prefix(tag);
    let (code, rep, run) = run_to_end(&prefix, args);
    assert_eq!(code, Some(0), "{}", run.stderr());
    (run.report_dir(), rep, run)
}

/// Messages of the cores' channels the run itself counts as lost: not received by the supervisor (a
/// stall of its CPU can overrun a subscriber's buffer), dropped by its recorder, or lost by the
/// estimator. A replay may stop early only when one of these is not 0.
fn lost(rep: &supervisor::report::RunReport) -> u64 {
    let c = &rep.counts;
    let dropped: u64 = rep.recording.as_ref().map_or(0, |r| {
        [
            "/plant/state",
            "/controller/command",
            "/estimator/impedance",
        ]
        .iter()
        .map(|t| r.dropped.get(*t).copied().unwrap_or(0))
        .sum()
    });
    c.lost_states + c.lost_commands + c.lost_profiles + c.estimator_lost_samples + dropped
}

#[test]
fn a_5_s_run_with_an_estimator_restart_replays_bit_for_bit() {
    let _g = serial();
    let (dir, rep, run) = recorded_run_and_report(
        "replay",
        &["--duration", "5", "--inject", "kill:estimator@2"],
    );
    let (code, out, err) = replay_cli(&[dir.to_str().unwrap(), "--json"]);
    assert_eq!(code, Some(0), "{out}{err}\n{}", run.stderr());
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    let (_, rec) = recording_of(&dir);
    // Every recorded command and profile compared and equal, unless the run lost one of the
    // messages a core needs (then the replay stops there, and says so).
    let lost = lost(&rep);
    let c = &r["controller"];
    assert_eq!(c["equal"], c["compared"], "{out}");
    assert!(c["first_divergence"].is_null(), "{out}");
    match c["gap"].is_null() {
        true => assert_eq!(c["compared"], rec.commands.len() as u64, "{out}"),
        false => assert!(lost > 0, "a gap the run did not count: {out}"),
    }
    let compared = c["compared"].as_u64().unwrap() as usize;
    assert!(compared > 1000, "{out}");
    let e = &r["estimator"];
    assert_eq!(e["equal"], e["compared"], "{out}");
    assert!(e["first_divergence"].is_null(), "{out}");
    match e["gap"].is_null() {
        true => {
            assert_eq!(e["compared"], rec.profiles.len() as u64, "{out}");
            assert_eq!(
                e["processes"], 2,
                "the restarted estimator is replayed too: {out}"
            );
        }
        false => assert!(lost > 0, "a gap the run did not count: {out}"),
    }
    assert!(
        r["recorded_by"].as_str().unwrap().starts_with("0."),
        "{out}"
    );

    // One recorded command altered in its last bit: the replay names that tick and field.
    let k = compared / 2;
    let mut altered = rec.clone();
    let g = &mut altered.commands[k].output.adaptive_gain[1];
    *g = f64::from_bits(g.to_bits() ^ 1);
    let cfg = replay::config_of(&altered, "altered", None).unwrap();
    let d = replay::controller::replay(&altered, &cfg);
    let first = d.first_divergence.expect("the altered bit is found");
    assert_eq!(first.seq, rec.commands[k].seq);
    assert_eq!(first.field, "adaptive_gain[1]");
    assert_eq!(first.recorded.to_bits() ^ 1, first.replayed.to_bits());
    // Only that command differs: the replay is open loop on the recorded states.
    assert_eq!(d.equal + 1, d.compared);

    // One state removed: the replay stops at the command that answered it, and says why.
    let mut gap = rec.clone();
    let seq = rec.commands[k].seq;
    gap.states.remove(&seq);
    let d = replay::controller::replay(&gap, &cfg);
    let why = d.gap.expect("the gap is named").why;
    assert!(why.contains(&format!("state of seq {seq}")), "{why}");
    assert_eq!(d.compared, k as u64);
    assert!(d.first_divergence.is_none());
    // The estimator drained that state in some period: it stops there too.
    let e = replay::estimator::replay(&gap, &cfg);
    assert!(
        e.gap
            .is_some_and(|g| g.why.contains("not in the recording"))
    );
}

#[test]
fn a_10_khz_run_replays_bit_for_bit() {
    let _g = serial();
    let prefix = unique_prefix("replay10k");
    let (code, rep, run) = run_to_end(&prefix, &["--preset", "paper-10k", "--duration", "5"]);
    // At 10 kHz the host's stalls of a few ms each cost 20 periods or more: a run whose own report
    // measured stalls may rightly end in a starvation stop (found once at 57230c8, idle: 23 stalls
    // of 2-4 ms in 1.3 s, CommandRateLow at 2.97 s). It replays bit for bit all the same, which is
    // what this test is about; any other end fails.
    let starved = STARVATION_STOPS.contains(&safe_stop_reason(&rep));
    assert!(
        code == Some(0) || (code == Some(3) && starved && rep.stalls.count > 0),
        "exit {code:?}, {:?}\n{}",
        rep.safe_stop,
        run.stderr()
    );
    let dir = run.report_dir();
    let (code, out, err) = replay_cli(&[dir.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{out}{err}\n{}", run.stderr());
    let (bytes, _) = recording_of(&dir);
    let r = replay::replay(&bytes, "run.mcap", None).unwrap();
    assert!(r.all_equal(), "{}", r.text());
    // Compared up to the recording's end or its first gap (the recorder counts what it drops).
    assert!(r.controller.compared > 1000, "{}", r.text());
    assert_eq!(r.controller.compared, r.controller.equal, "{}", r.text());
    assert!(r.estimator.compared > 10, "{}", r.text());
}

#[test]
fn a_what_if_names_where_the_commands_depart_and_an_unchanged_config_does_not() {
    let _g = serial();
    let (dir, _run) = recorded_run("whatif", &["--duration", "3"]);
    let prefix = unique_prefix("whatifc");
    let same = write_config(&prefix, "same.toml", "");
    let (code, out, err) = replay_cli(&[dir.to_str().unwrap(), "--with", same.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{out}{err}");
    // A larger K_1 (the filtered error's gain, (30)): the command departs at once, as it should.
    let changed = write_config(&prefix, "k1.toml", "[controller]\nk1 = [60.0, 60.0]\n");
    let (code, out, err) = replay_cli(&[
        dir.to_str().unwrap(),
        "--with",
        changed.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(code, Some(1), "{out}{err}");
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    let d = &r["controller"]["first_divergence"];
    // With --out, each command beside its recording: the recorded column is the recording's, the
    // replayed one departs where the replay said.
    let side = scratch(&prefix).join("side");
    let (code, _, err) = replay_cli(&[
        dir.to_str().unwrap(),
        "--with",
        changed.to_str().unwrap(),
        "--out",
        side.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(1), "{err}");
    let csv = std::fs::read_to_string(side.join("commands.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv
        .lines()
        .skip(1)
        .map(|l| l.split(',').collect())
        .collect();
    assert_eq!(
        rows.len() as u64,
        r["controller"]["compared"].as_u64().unwrap()
    );
    let (_, rec) = recording_of(&dir);
    let first = rows
        .iter()
        .position(|c| c[2] != c[4] || c[3] != c[5])
        .unwrap();
    assert_eq!(rows[first][0], d["seq"].to_string(), "{:?}", rows[first]);
    assert_eq!(
        rows[first][2].parse::<f64>().unwrap(),
        rec.commands[first].output.u[0]
    );
    assert!(side.join("commands.png").exists());
    assert!(d["field"].as_str().is_some(), "{out}");
    assert!(
        r["controller"]["equal"].as_u64().unwrap()
            < r["controller"]["compared"].as_u64().unwrap() / 2,
        "{out}"
    );
    // A what-if that is not a valid config is refused, naming the field.
    let bad = write_config(&prefix, "bad.toml", "[controller]\nmu = -0.5\n");
    let (code, _, err) = replay_cli(&[dir.to_str().unwrap(), "--with", bad.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("mu"), "{err}");
}

#[test]
fn a_cut_recording_replays_to_its_cut_and_one_without_a_config_is_refused() {
    let _g = serial();
    let (dir, _run) = recorded_run("replaycut", &["--duration", "3"]);
    let prefix = unique_prefix("replaycutc");
    let scratch = scratch(&prefix);
    // Cut at two thirds, as a SIGKILL of the supervisor in a chunk's write would leave it.
    let bytes = std::fs::read(dir.join("run.mcap")).unwrap();
    let cut = scratch.join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let (code, out, err) = replay_cli(&[cut.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{out}{err}");
    assert!(out.contains("the recording is cut"), "{out}");
    let r = replay::replay(&bytes[..bytes.len() * 2 / 3], "cut", None).unwrap();
    assert!(r.controller.compared > 100, "{}", r.text());
    assert!(r.cut.is_some());

    // An incident cut from it: from the start to 1.5 s, replayed on its own, all equal; a window
    // that does not read, or a file that is there, is refused.
    let out = scratch.join("incident.mcap");
    let d = dir.to_str().unwrap();
    let (code, text, err) = replay_cli(&[d, "--export", "1..1.5", out.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{text}{err}");
    let full = replay::replay(&bytes, "full", None).unwrap();
    let part = replay::replay(&std::fs::read(&out).unwrap(), "cut", None).unwrap();
    assert!(part.all_equal(), "{}", part.text());
    // To 1.5 s, or to a message the run lost before it (a gap the full replay stops at too).
    let to_gap = part.controller.gap.is_some() && full.controller.gap.is_some();
    assert!(part.controller.compared > 1000 || to_gap, "{}", part.text());
    assert!(
        part.controller.compared <= full.controller.compared,
        "{}",
        part.text()
    );
    let (code, _, err) = replay_cli(&[d, "--export", "1..1.5", out.to_str().unwrap()]);
    assert_eq!(code, Some(2), "an existing file is not replaced: {err}");
    let (code, _, err) = replay_cli(&[d, "--export", "2..1", scratch.join("x").to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("T0 < T1"), "{err}");

    // A recording with no config attachment: exit 2, saying what is missing.
    let bare = scratch.join("bare.mcap");
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create(&bare).unwrap(),
    ))
    .unwrap();
    w.finish().unwrap();
    drop(w);
    let (code, _, err) = replay_cli(&[bare.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("config.toml"), "{err}");
    // And a file that is no recording at all.
    let junk = scratch.join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file").unwrap();
    let (code, _, err) = replay_cli(&[junk.to_str().unwrap()]);
    assert_eq!(code, Some(2), "{err}");
    let _ = std::fs::remove_dir_all(&scratch);
}

#[test]
fn a_run_that_safe_stops_replays_the_same_trip_at_the_same_tick_with_the_same_value() {
    let _g = serial();
    let wall = system_tests::scenario_path("wall-unsensed");
    for (tag, args, reason) in [
        (
            "replaywall",
            &["--duration", "9", "--config", wall.to_str().unwrap()][..],
            "TdeErrorSaturated",
        ),
        (
            "replaynan",
            &["--duration", "4", "--inject", "nan-command@2"][..],
            "NonFiniteValue",
        ),
    ] {
        let prefix = unique_prefix(tag);
        let (code, rep, run) = run_to_end(&prefix, args);
        assert_eq!(code, Some(3), "{}", run.stderr());
        assert_eq!(safe_stop_reason(&rep), reason);
        let (bytes, _) = recording_of(&run.report_dir());
        let r = replay::replay(&bytes, tag, None).unwrap();
        assert!(r.all_equal(), "{}", r.text());
        let (recorded, replayed) = (
            r.triggers.recorded.clone().unwrap(),
            r.triggers.replayed.clone().unwrap(),
        );
        assert_eq!(recorded, replayed, "{}", r.text());
        assert_eq!(replayed.reason, reason);
        // The tick is the report's: the simulated time of the data that tripped.
        let at = safe_stop(&rep).sim_time_s.expect("a data trigger's time");
        assert_eq!(replayed.sim_time_s, Some((at * 1e6).round() / 1e6));
        if reason == "TdeErrorSaturated" {
            assert_eq!(
                replayed.value.parse::<f64>().unwrap(),
                safe_stop(&rep).value
            );
            // A what-if on a trigger limit: twice the TDE limit would not have tripped there.
            let twice = write_config(&prefix, "limit.toml", "[safety]\ntde_error_limit = 5.0\n");
            let text = std::fs::read_to_string(&twice).unwrap();
            let w = replay::replay(&bytes, tag, Some((&text, "limit.toml"))).unwrap();
            assert!(!w.triggers.equal, "{}", w.text());
            assert!(
                w.triggers
                    .replayed
                    .as_ref()
                    .is_none_or(|t| t.sim_time_s > replayed.sim_time_s),
                "{}",
                w.text()
            );
        }
    }
}

/// The first tick in `from..until` at which the recorded controller was due a new profile but kept
/// the old one more than 3 ticks longer than the estimator's period (10 ticks at 1 kHz): the
/// estimator's CPU was taken from it, say. The lockstep picks each profile up at the next tick, so
/// from there it computes what the recorded controller did not.
fn first_late_profile(rec: &Recording, from: u64, until: u64) -> Option<u64> {
    let cfg = replay::config_of(rec, "run.mcap", None).unwrap();
    let every = u64::from(cfg.timing.estimator_decimation());
    let mut kept: Option<(u64, u64)> = None;
    for c in rec
        .commands
        .iter()
        .filter(|c| (from..until).contains(&c.seq))
    {
        let Some(profile) = c.impedance_seq else {
            continue;
        };
        match kept {
            Some((p, since)) if p == profile && c.seq - since > every + 3 => {
                return Some(since + every + 1);
            }
            Some((p, _)) if p == profile => {}
            _ => kept = Some((profile, c.seq)),
        }
    }
    None
}

/// The estimator stopped 0.3 s at 10.1 s (as when the hypervisor takes its CPU): the controller
/// keeps its last profile through it, the plant misses no command, and a resim from 10 s, whose
/// estimator is never late, may depart from the recording, but not before that late profile.
#[test]
fn a_resim_through_a_stopped_estimator_departs_only_after_the_profile_it_was_late_with() {
    let _g = serial();
    let args = ["--duration", "12", "--inject", "stop:estimator@10.1+0.3"];
    let (dir, rep, _run) = recorded_run_and_report("resimlate", &args);
    let (_, rec) = recording_of(&dir);
    // The profile due just before the stop may be the late one: the estimator wakes a few ms late
    // on its own (found idle at 85205aa: late from 10097, the stop at the monitor's 10.11 s, the
    // plant 4 ticks behind the monitor after two 2 ms plant-only stalls), so from a period before.
    let every = u64::from(
        replay::config_of(&rec, "run.mcap", None)
            .unwrap()
            .timing
            .estimator_decimation(),
    );
    let late = first_late_profile(&rec, 10_000, 11_000).expect("a profile kept late");
    assert!((10_100 - every..10_130).contains(&late), "late from {late}");
    let d = dir.to_str().unwrap();
    let (code, out, err) = replay_cli(&[d, "--resim", "10", "--for", "1", "--json"]);
    if code == Some(2) && lost(&rep) > 0 {
        eprintln!(
            "the recording lost {} messages: --resim refused",
            lost(&rep)
        );
        return;
    }
    let r: serde_json::Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {err}"));
    let departs = r["departs"]["seq"].as_u64().unwrap_or(u64::MAX);
    assert!(
        departs >= late,
        "departs at {departs}, before {late}: {out}"
    );
}

/// `--resim 10` of a 12 s `default` run: the lockstep, started from the recorded state at 10 s with
/// the controller and estimator replayed up to it, stays within 1e-6 m of the recording for a second
/// (unless the recorded run missed a command there, or its controller picked a profile up late: the
/// plant then held the last command, or the controller used the older profile, which the lockstep
/// never does; it must not depart before that). A changed gain departs; --out writes
/// the ticks side by side and refuses a directory that is there; a T past the end is refused.
#[test]
fn a_resim_from_10_s_stays_within_a_micrometre_for_a_second_and_a_changed_gain_departs() {
    let _g = serial();
    let (dir, rep, _run) = recorded_run_and_report("resim", &["--duration", "12"]);
    let d = dir.to_str().unwrap();
    let (code, out, err) = replay_cli(&[d, "--resim", "10", "--for", "1", "--json"]);
    // A recording that lost a message the cores need before 10 s (counted by the run: found under
    // steals at a6ab72a, a profile the recorder dropped) cannot be resimulated from there, and the
    // tool must say so (exit 2, naming it) rather than resimulate from a wrong state.
    if code != Some(0) && lost(&rep) > 0 {
        assert_eq!(code, Some(2), "{out}{err}");
        assert!(err.contains("is not in the recording"), "{err}");
        eprintln!(
            "the recording lost {} messages: --resim 10 refused, as it must",
            lost(&rep)
        );
        return;
    }
    let r: serde_json::Value = serde_json::from_str(&out).unwrap_or_else(|e| panic!("{e}: {err}"));
    let (_, rec) = recording_of(&dir);
    let from = r["from_seq"].as_u64().unwrap();
    let misses = |s: u64| {
        rec.states
            .range(..=s)
            .next_back()
            .map(|(_, s)| s.missed_commands)
    };
    let first_miss = (from..from + 1000).find(|s| misses(*s) > misses(from));
    let late = first_late_profile(&rec, from, from + 1000);
    let disturbed = first_miss.into_iter().chain(late).min();
    assert!(
        (9.999..10.001).contains(&r["from_t"].as_f64().unwrap()),
        "{out}"
    );
    match disturbed {
        None => {
            assert_eq!(code, Some(0), "{out}{err}");
            assert!(
                r["max_deviation_first_s_m"].as_f64().unwrap() <= 1e-6,
                "{out}"
            );
            assert!(r["compared"].as_u64().unwrap() >= 900, "{out}");
        }
        Some(m) => {
            let departs = r["departs"]["seq"].as_u64().unwrap_or(u64::MAX);
            assert!(
                departs >= m,
                "departs at {departs}, before the miss or late profile at {m}: {out}"
            );
        }
    }
    // A larger K_1 (30): closed loop, the robot goes elsewhere.
    let prefix = unique_prefix("resimc");
    let k1 = write_config(&prefix, "k1.toml", "[controller]\nk1 = [60.0, 60.0]\n");
    let out_dir = scratch(&prefix).join("side");
    let (code, text, err) = replay_cli(&[
        d,
        "--resim",
        "10",
        "--with",
        k1.to_str().unwrap(),
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    assert_eq!(code, Some(1), "{text}{err}");
    assert!(text.contains("departs from the recording at seq"), "{text}");
    let csv = std::fs::read_to_string(out_dir.join("resim.csv")).unwrap();
    assert!(csv.starts_with("seq,t_s,x_recorded"), "{csv:.200}");
    assert!(csv.lines().count() > 900, "{} lines", csv.lines().count());
    assert!(out_dir.join("resim.png").exists());
    let (code, _, err) = replay_cli(&[d, "--resim", "10", "--out", out_dir.to_str().unwrap()]);
    assert_eq!(code, Some(2), "an existing --out is refused: {err}");
    assert!(err.contains("does not exist"), "{err}");
    let (code, _, err) = replay_cli(&[d, "--resim", "99"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(err.contains("no state at or after 99"), "{err}");
    let _ = std::fs::remove_dir_all(scratch(&prefix));
}

/// A copy of `bytes` as a file at `out`: every attachment, metadata record and message, each message
/// through `edit` (None: left out; Some: its new data).
fn rewrite(bytes: &[u8], out: &Path, mut edit: impl FnMut(&mcap::Message, u64) -> Option<Vec<u8>>) {
    let mut w = mcap::Writer::new(std::io::BufWriter::new(
        std::fs::File::create_new(out).unwrap(),
    ))
    .unwrap();
    for record in mcap::read::LinearReader::new(bytes).unwrap() {
        match record.unwrap() {
            mcap::records::Record::Attachment { header, data, .. } => w
                .attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })
                .unwrap(),
            mcap::records::Record::Metadata(m) => w.write_metadata(&m).unwrap(),
            _ => {}
        }
    }
    let mut seen = std::collections::HashMap::new();
    for m in mcap::MessageStream::new(bytes).unwrap() {
        let m = m.unwrap();
        let k = seen.entry(m.channel.topic.clone()).or_insert(0u64);
        *k += 1;
        if let Some(data) = edit(&m, *k - 1) {
            w.write(&mcap::Message {
                data: data.into(),
                ..m
            })
            .unwrap();
        }
    }
    w.finish().unwrap();
}

/// A recorded protobuf message, decoded through its channel's schema.
fn decoded(m: &mcap::Message) -> prost_reflect::DynamicMessage {
    let s = m.channel.schema.as_ref().unwrap();
    let pool = prost_reflect::DescriptorPool::decode(&s.data[..]).unwrap();
    let desc = pool.get_message_by_name(&s.name).unwrap();
    prost_reflect::DynamicMessage::decode(desc, &m.data[..]).unwrap()
}

/// A recorded message decoded, changed by `f` and encoded again.
fn altered(m: &mcap::Message, f: impl FnOnce(&mut prost_reflect::DynamicMessage)) -> Vec<u8> {
    let mut v = decoded(m);
    f(&mut v);
    prost::Message::encode_to_vec(&v)
}

/// Files, not structures: a copy of run.mcap with one command's adaptive gain altered in its last bit
/// names that command's tick and field (exit 1); a copy with one state left out names the gap (the
/// controller and the estimator stop there), exit 0 up to it.
#[test]
fn a_file_with_one_command_altered_in_its_last_bit_or_one_state_removed_is_named() {
    let _g = serial();
    let (dir, rep, _run) = recorded_run_and_report("replayfile", &["--duration", "3"]);
    let (bytes, rec) = recording_of(&dir);
    let scratch = scratch(&unique_prefix("replayfilec"));
    // The command altered is halfway into what the untouched file replays: all of it, unless the
    // run lost a message a core needs (a steal of the supervisor's CPU can overrun its subscriber;
    // found under steals at b74f99a: 6 profiles lost before the middle), then up to that gap.
    let (code, out, err) = replay_cli(&[dir.to_str().unwrap(), "--json"]);
    assert_eq!(code, Some(0), "{out}{err}");
    let untouched: serde_json::Value = serde_json::from_str(&out).unwrap();
    let replayable = match untouched["controller"]["gap"]["published"].as_u64() {
        None => rec.commands.len() as u64,
        Some(at) => {
            assert!(lost(&rep) > 0, "a gap the run did not count: {out}");
            at - 1
        }
    };
    assert!(replayable >= 2, "{out}");
    let k = replayable / 2;
    let target = rec.commands[k as usize];
    let flipped = scratch.join("flipped.mcap");
    rewrite(&bytes, &flipped, |m, i| {
        Some(match m.channel.topic.as_str() {
            "/controller/command" if i == k => altered(m, |v| {
                let mut g = target.output.adaptive_gain;
                g[1] = f64::from_bits(g[1].to_bits() ^ 1);
                let list = g.map(prost_reflect::Value::F64).to_vec();
                v.set_field_by_name("adaptive_gain", prost_reflect::Value::List(list));
            }),
            _ => m.data.to_vec(),
        })
    });
    let (code, out, err) = replay_cli(&[flipped.to_str().unwrap(), "--json"]);
    assert_eq!(code, Some(1), "{out}{err}");
    let r: serde_json::Value = serde_json::from_str(&out).unwrap();
    let d = &r["controller"]["first_divergence"];
    assert_eq!(d["seq"], target.seq, "{out}");
    assert_eq!(d["field"], "adaptive_gain[1]", "{out}");
    assert_eq!(
        r["controller"]["equal"].as_u64().unwrap() + 1,
        r["controller"]["compared"].as_u64().unwrap()
    );

    let removed = scratch.join("removed.mcap");
    rewrite(&bytes, &removed, |m, _| {
        let is_target = m.channel.topic == "/plant/state"
            && decoded(m).get_field_by_name("seq").and_then(|s| s.as_u64()) == Some(target.seq);
        (!is_target).then(|| m.data.to_vec())
    });
    let (code, out, err) = replay_cli(&[removed.to_str().unwrap()]);
    assert_eq!(code, Some(0), "a gap is no divergence: {out}{err}");
    assert!(
        out.contains(&format!("state of seq {}", target.seq)),
        "{out}"
    );
    let _ = std::fs::remove_dir_all(&scratch);
}
