//! A client of the measured stack's live view that subscribes to every channel and reads all it
//! gets, on a thread of its own, until the run closes it (`stack-latency --recording live`).

use anyhow::{Context as _, Result};
use stack_tools::foxglove_client::{Client, Received, address_in};

/// Connects to the live view named in the run's `stderr` and drains it on a thread of its own,
/// which ends with the run (its server closes the connection).
pub(crate) fn drain(stderr: &str) -> Result<()> {
    let addr = address_in(stderr).context("the run printed no live view address")?;
    let mut c = Client::connect(&addr, std::time::Duration::from_millis(200))
        .map_err(anyhow::Error::msg)?;
    std::thread::spawn(move || while !matches!(c.read(), Received::Closed) {});
    Ok(())
}
