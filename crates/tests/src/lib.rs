//! Support for the system tests and the stack benchmarks: the processes of a run, and the seeded
//! generator of fault campaigns. The tests themselves live in tests/.

use rand::SeedableRng;
use rand::rngs::StdRng;

/// Live processes whose command line holds `--prefix <prefix>`: (pid, comm). Zombies are left out.
pub fn processes_of(prefix: &str) -> Vec<(i32, String)> {
    let mut v = Vec::new();
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return v;
    };
    for e in rd.flatten() {
        let Some(pid) = e.file_name().to_str().and_then(|s| s.parse::<i32>().ok()) else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<&[u8]> = cmd.split(|b| *b == 0).collect();
        if !args
            .windows(2)
            .any(|w| w[0] == b"--prefix" && w[1] == prefix.as_bytes())
        {
            continue;
        }
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        if stat.contains(") Z ") {
            continue;
        }
        let comm = std::fs::read_to_string(e.path().join("comm"))
            .unwrap_or_default()
            .trim()
            .to_string();
        v.push((pid, comm));
    }
    v
}

/// The seeded generator of a reproducible fault campaign.
pub fn campaign_rng(seed: u64) -> StdRng {
    StdRng::seed_from_u64(seed)
}
