//! The IRQ half of the shield: every IRQ that may be steered is steered off the shielded CPUs
//! (`/proc/irq/<n>/smp_affinity_list`), and so is the default of IRQs set up later
//! (`/proc/irq/default_smp_affinity`, a hex mask).

use crate::priority::parse_cpu_list;

const PROC_IRQ: &str = "/proc/irq";

/// Every IRQ and its CPUs now, by number.
pub fn current() -> Vec<(u32, Vec<usize>)> {
    let mut irqs: Vec<(u32, Vec<usize>)> = std::fs::read_dir(PROC_IRQ)
        .map(|d| {
            d.filter_map(|e| e.ok()?.file_name().to_str()?.parse::<u32>().ok())
                .filter_map(|n| Some((n, cpus_of(n)?)))
                .collect()
        })
        .unwrap_or_default();
    irqs.sort_unstable();
    irqs
}

/// The CPUs of IRQ `n`.
pub fn cpus_of(n: u32) -> Option<Vec<usize>> {
    let p = format!("{PROC_IRQ}/{n}/smp_affinity_list");
    std::fs::read_to_string(p).ok().map(|t| parse_cpu_list(&t))
}

/// Sets the CPUs of IRQ `n`.
pub fn set(n: u32, cpus: &[usize]) -> std::io::Result<()> {
    let list = crate::priority::cpu_list_text(cpus);
    std::fs::write(format!("{PROC_IRQ}/{n}/smp_affinity_list"), list)
}

/// The default mask of new IRQs, as the kernel writes it.
pub fn default_mask() -> Option<String> {
    let t = std::fs::read_to_string(format!("{PROC_IRQ}/default_smp_affinity")).ok()?;
    Some(t.trim().to_string())
}

/// Sets the default mask of new IRQs (a hex mask, as [`default_mask`] reads it).
pub fn set_default_mask(mask: &str) -> std::io::Result<()> {
    std::fs::write(format!("{PROC_IRQ}/default_smp_affinity"), mask)
}

/// The CPUs of a kernel hex mask ("3", "00000001,00000003": 32-bit groups, the highest first).
pub fn mask_cpus(mask: &str) -> Vec<usize> {
    let groups: Vec<&str> = mask.trim().split(',').collect();
    let mut cpus = Vec::new();
    for (i, g) in groups.iter().rev().enumerate() {
        let bits = u32::from_str_radix(g, 16).unwrap_or(0);
        cpus.extend((0..32).filter(|b| bits & (1 << b) != 0).map(|b| i * 32 + b));
    }
    cpus
}

/// The kernel hex mask of `cpus` (32-bit groups, the highest first, without leading zero groups).
pub fn cpus_mask(cpus: &[usize]) -> String {
    let n = cpus.iter().max().map_or(1, |m| m / 32 + 1);
    let mut groups = vec![0u32; n];
    for c in cpus {
        groups[c / 32] |= 1 << (c % 32);
    }
    let v: Vec<String> = groups.iter().rev().map(|g| format!("{g:08x}")).collect();
    v.join(",")
}

/// `cpus` without the `shielded` ones; `fallback` when nothing is left.
pub fn steered(cpus: &[usize], shielded: &[usize], fallback: &[usize]) -> Vec<usize> {
    let kept: Vec<usize> = cpus
        .iter()
        .filter(|c| !shielded.contains(c))
        .copied()
        .collect();
    if kept.is_empty() {
        fallback.to_vec()
    } else {
        kept
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn masks_read_and_write_as_the_kernel_does() {
        assert_eq!(mask_cpus("3\n"), vec![0, 1]);
        assert_eq!(mask_cpus("00000001,00000002"), vec![1, 32]);
        assert_eq!(cpus_mask(&[0, 1]), "00000003");
        assert_eq!(mask_cpus(&cpus_mask(&[1, 32, 70])), vec![1, 32, 70]);
    }

    #[test]
    fn an_irq_is_steered_off_the_shield_or_onto_the_rest() {
        assert_eq!(steered(&[0, 1], &[1], &[0]), vec![0]);
        assert_eq!(steered(&[1], &[1], &[0]), vec![0]);
        assert_eq!(steered(&[0], &[1], &[0]), vec![0]);
    }
}
