//! The heap of a command that loads a large state: transparent huge pages for it.
//!
//! A short command (`ephe ask`, `ephe tell`) on a state of n^2 values (CMA-ES or ephe_full
//! at 256 parameters: a file of 0.4 to 1.1 MB, matrices of 512 kB, their copies and the
//! linear algebra's scratch) touches 3 to 4 MB of fresh memory, about 900 pages of 4 kB.
//! On the machines this project is measured on (small virtual machines) each such page
//! costs 2.5 to 3.5 us to fault in, most of what the command costs beside its process
//! start; a 2 MB huge page costs 0.13 to 0.25 ms, 0.25 to 0.5 us per 4 kB of it (measured,
//! docs/PERFORMANCE.md). So before such a state is read, the heap is made to hold the
//! command's large blocks and asked to be backed by huge pages (`madvise(MADV_HUGEPAGE)`,
//! which the kernel's default `madvise` mode of transparent huge pages honours).
//!
//! Only where memory lies and how it is backed change, never a value: every result is the
//! same bit for bit. Smaller states keep the one 8 MB block of before (a huge page would cost
//! them more than the few pages they touch).

/// The state size from which the heap is prepared: below it a command touches fewer pages
/// than one huge page is worth.
const LARGE_STATE_BYTES: u64 = 256 << 10;

/// A huge page of x86-64 and aarch64 Linux (with 4 kB base pages).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const HUGE_PAGE: usize = 2 << 20;

/// The heap reserved per byte of state: the file's bytes, the matrices decoded from it and
/// the copies and scratch of a load, an update and a save.
/// (ephe_full's tell holds C, its factor, the new C and the factor's trial and kept
/// buffers at once: about 16 times its CBOR state; address space only until touched).
const RESERVE_PER_STATE_BYTE: u64 = 16;

/// glibc's largest mmap threshold on 64-bit systems (`DEFAULT_MMAP_THRESHOLD_MAX`): blocks
/// up to this size are taken from the heap.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
const MAX_HEAP_BLOCK: usize = 32 << 20;

/// [`prepare_for_state`] for the state file at `path` as it is now (a file that changes
/// before it is read only makes the preparation fit less well). For the short commands
/// (`ask`, `tell`, `status`) only: a long one (`drive`) keeps the allocator's defaults,
/// which return freed memory to the system.
pub fn prepare_for_state_file(path: &std::path::Path) {
    prepare_for_state(std::fs::metadata(path).map_or(0, |m| m.len()));
}

/// Prepares the heap for reading a state file of `bytes` bytes (once per process; later
/// calls do nothing).
///
/// With glibc on Linux and a state of at least 256 kB: blocks up to 32 MB come from the
/// heap and freed memory stays there for reuse (`mallopt`), and a stretch of the heap of
/// sixteen times the state (at least 8 MB) is reserved and advised for huge pages.
/// Elsewhere, and for smaller states: one untouched 8 MB block is allocated and freed,
/// which raises glibc's dynamic mmap threshold so that freed blocks of a state are reused
/// instead of unmapped (with another allocator, one allocation and its free).
pub fn prepare_for_state(bytes: u64) {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let reserve = bytes.saturating_mul(RESERVE_PER_STATE_BYTE);
        if bytes < LARGE_STATE_BYTES || !huge_pages_for_heap(reserve) {
            // black_box: an allocation freed unused may otherwise be removed.
            drop(std::hint::black_box(Vec::<u8>::with_capacity(8 << 20)));
        }
    });
}

/// Reserves `reserve` bytes (8 to 26 MB) at the top of glibc's heap and advises the huge
/// pages within them; false where glibc refuses the thresholds (then the ones it took
/// stay: both only keep large blocks in the heap).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn huge_pages_for_heap(reserve: u64) -> bool {
    // The block below is the reserve and two huge pages (the stretch up to the first
    // boundary, and the padding after it): below the heap's largest block (a block of the
    // threshold's size itself is mapped apart, where no advice on the heap reaches it).
    let reserve = usize::try_from(reserve)
        .unwrap_or(MAX_HEAP_BLOCK)
        .clamp(4 * HUGE_PAGE, MAX_HEAP_BLOCK - 3 * HUGE_PAGE);
    // SAFETY: mallopt sets the allocator's parameters and touches no memory; glibc takes
    // its own lock for it, so another thread's allocations (a test harness's) are safe.
    // Each call returns 0 when glibc refuses the value, which is then left as it was.
    let set = unsafe {
        libc::mallopt(libc::M_MMAP_THRESHOLD, MAX_HEAP_BLOCK as libc::c_int) == 1
            && libc::mallopt(libc::M_TRIM_THRESHOLD, (2 * MAX_HEAP_BLOCK) as libc::c_int) == 1
    };
    if !set {
        return false;
    }
    // A block of `reserve` bytes and two huge pages more, freed untouched: it stays at the top
    // of the heap (below the trim threshold), where the command's next blocks are carved
    // from.
    let block = std::hint::black_box(Vec::<u8>::with_capacity(reserve + 2 * HUGE_PAGE));
    let start = block.as_ptr() as usize;
    drop(block);
    // The stretch below a huge page boundary is taken by a block that is never touched
    // nor freed (address space only, at most 2 MB), so that the blocks that follow start at
    // the boundary (a huge page cannot straddle it), and always at the same offset from it
    // whatever the heap's randomised start: a block's alignment never depends on it.
    let mut first = start.next_multiple_of(HUGE_PAGE);
    if first - start < 4096 {
        first += HUGE_PAGE;
    }
    std::mem::forget(std::hint::black_box(Vec::<u8>::with_capacity(
        first - start - 32,
    )));
    let end = (start + reserve + 2 * HUGE_PAGE) / HUGE_PAGE * HUGE_PAGE;
    if end > first {
        // SAFETY: MADV_HUGEPAGE is advice on how the range's pages are backed; it never
        // changes memory's contents or mappings, and the range lies within the heap block
        // just freed (glibc keeps it mapped: below the trim threshold). A refusal (a
        // kernel without transparent huge pages) only leaves the pages small.
        unsafe {
            libc::madvise(first as *mut libc::c_void, end - first, libc::MADV_HUGEPAGE);
        }
    }
    true
}

/// Elsewhere the allocator's defaults stay.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn huge_pages_for_heap(_reserve: u64) -> bool {
    false
}
