//! Helpers shared by the benches and the system tests: the processes of a run, and a seeded generator
//! for fault campaigns.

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

/// A small deterministic generator (PCG-style LCG) for reproducible fault campaigns.
pub struct Lcg(pub u64);

impl Lcg {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
}
