//! A state file replaced through its spare (`ephe::files::replace_state_with`): the file
//! replaced becomes the spare that the next state is written over, and nothing that is not
//! the state's own previous file is ever written.

use ephe::Error;
use ephe::files::{StateLock, replace_state_with, spare_path};
use std::path::Path;

fn save(path: &Path, lock: &StateLock, bytes: &[u8]) -> ephe::Result<()> {
    replace_state_with(path, lock, true, |out| {
        out.write_all(bytes)
            .map_err(|e| Error::InvalidState(e.to_string()))
    })
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn inode(path: &Path) -> u64 {
    use std::os::unix::fs::MetadataExt;
    std::fs::symlink_metadata(path).unwrap().ino()
}

#[test]
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn each_save_writes_over_the_spare_and_swaps_it_in() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let spare = spare_path(&path);
    assert_eq!(spare, dir.path().join(".run.json.ephe-spare"));
    let lock = StateLock::acquire(&path, false).unwrap();
    save(&path, &lock, &[b'a'; 300_000]).unwrap();
    assert!(!spare.exists(), "a new state has no previous file to keep");
    save(&path, &lock, b"second").unwrap();
    // The first file is kept as the spare (a link made before the rename).
    assert_eq!(std::fs::read(&path).unwrap(), b"second");
    assert_eq!(std::fs::read(&spare).unwrap(), vec![b'a'; 300_000]);
    let (state_inode, spare_inode) = (inode(&path), inode(&spare));
    // From now on the spare is written over, cut to its new length and swapped in.
    save(&path, &lock, b"third state").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"third state");
    assert_eq!(std::fs::read(&spare).unwrap(), b"second");
    assert_eq!((inode(&path), inode(&spare)), (spare_inode, state_inode));
    save(&path, &lock, &[b'd'; 100_000]).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), vec![b'd'; 100_000]);
    assert_eq!(std::fs::read(&spare).unwrap(), b"third state");
    assert_eq!((inode(&path), inode(&spare)), (state_inode, spare_inode));
}

#[test]
fn a_save_that_fails_midway_leaves_the_state() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let lock = StateLock::acquire(&path, false).unwrap();
    for contents in [&b"one"[..], b"two", b"three"] {
        save(&path, &lock, contents).unwrap();
    }
    // Twice: once over the spare, once after (the spare then holds the part written).
    for _ in 0..2 {
        let e = replace_state_with(&path, &lock, true, |out| {
            out.write_all(&[b'x'; 200_000]).unwrap();
            Err(Error::InvalidState("cannot serialise".into()))
        })
        .unwrap_err();
        assert!(e.to_string().contains("cannot serialise"), "{e}");
        assert_eq!(std::fs::read(&path).unwrap(), b"three");
    }
    save(&path, &lock, b"four").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"four");
}

#[test]
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn a_state_linked_elsewhere_is_never_made_a_spare() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let backup = dir.path().join("backup.json");
    std::fs::write(&path, b"kept by the user").unwrap();
    std::fs::hard_link(&path, &backup).unwrap();
    let lock = StateLock::acquire(&path, false).unwrap();
    for contents in [&b"one"[..], b"two", b"three"] {
        save(&path, &lock, contents).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), contents);
        assert_eq!(std::fs::read(&backup).unwrap(), b"kept by the user");
    }
}

#[test]
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn a_spare_that_is_not_the_states_own_file_is_never_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let spare = spare_path(&path);
    let other = dir.path().join("other.txt");
    let lock = StateLock::acquire(&path, false).unwrap();
    save(&path, &lock, b"one").unwrap();
    // A symbolic link in the spare's place, then a spare hard-linked elsewhere.
    std::fs::write(&other, b"not ephe's").unwrap();
    std::os::unix::fs::symlink(&other, &spare).unwrap();
    for contents in [&b"two"[..], b"three"] {
        save(&path, &lock, contents).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), contents);
        assert_eq!(std::fs::read(&other).unwrap(), b"not ephe's");
    }
    std::fs::remove_file(&spare).unwrap();
    std::fs::hard_link(&other, &spare).unwrap();
    for contents in [&b"four"[..], b"five"] {
        save(&path, &lock, contents).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), contents);
        assert_eq!(std::fs::read(&other).unwrap(), b"not ephe's");
    }
}

#[test]
#[cfg(unix)]
fn the_state_keeps_its_mode_through_the_spare() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let lock = StateLock::acquire(&path, false).unwrap();
    save(&path, &lock, b"one").unwrap();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
    for contents in [&b"two"[..], b"three", b"four"] {
        save(&path, &lock, contents).unwrap();
        let mode = std::fs::metadata(&path).unwrap().permissions().mode() & 0o7777;
        assert_eq!(mode, 0o600, "after {contents:?}");
    }
}

#[test]
fn a_lock_of_another_state_makes_no_spare() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let lock = StateLock::acquire(&dir.path().join("another.json"), false).unwrap();
    for contents in [&b"one"[..], b"two", b"three"] {
        save(&path, &lock, contents).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), contents);
    }
    assert!(!spare_path(&path).exists());
}

#[test]
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn after_a_chmod_no_file_of_the_old_mode_receives_a_later_state() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let spare = spare_path(&path);
    let lock = StateLock::acquire(&path, false).unwrap();
    for contents in [&b"one"[..], b"two", b"three"] {
        save(&path, &lock, contents).unwrap();
    }
    // Files opened while the state was 0644 (by anyone who could then).
    let mut opened: Vec<std::fs::File> = [&path, &spare]
        .iter()
        .map(|p| std::fs::File::open(p).unwrap())
        .collect();
    std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600)).unwrap();
    for contents in [&b"four"[..], b"five", b"six", b"seven"] {
        save(&path, &lock, contents).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), contents);
        for file in &mut opened {
            use std::io::{Read, Seek};
            let mut seen = Vec::new();
            file.rewind().unwrap();
            file.read_to_end(&mut seen).unwrap();
            assert!(
                seen == b"two" || seen == b"three",
                "an old file received {seen:?}"
            );
        }
        if spare.exists() {
            let mode = std::fs::metadata(&spare).unwrap().permissions().mode() & 0o7777;
            assert_eq!(mode, 0o600);
        }
    }
    assert!(spare.exists(), "a spare of the new mode is kept again");
}

#[test]
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn a_spare_that_a_reader_holds_is_not_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let spare = spare_path(&path);
    let lock = StateLock::acquire(&path, false).unwrap();
    for contents in [&b"one"[..], b"two"] {
        save(&path, &lock, contents).unwrap();
    }
    // A reader that opened the state before the last save, still reading: its shared lock.
    let reader = std::fs::File::open(&spare).unwrap();
    reader.lock_shared().unwrap();
    for contents in [&b"three"[..], b"four"] {
        save(&path, &lock, contents).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), contents);
        assert_eq!(std::fs::read(&spare).unwrap(), b"one");
    }
    drop(reader);
    save(&path, &lock, b"five").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"five");
    assert_eq!(std::fs::read(&spare).unwrap(), b"four");
}

#[test]
fn a_save_that_need_not_be_durable_never_writes_the_spare() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let lock = StateLock::acquire(&path, false).unwrap();
    for contents in [&b"one"[..], b"two", b"three"] {
        save(&path, &lock, contents).unwrap();
    }
    let spare = std::fs::read(spare_path(&path)).ok();
    replace_state_with(&path, &lock, false, |out| {
        out.write_all(b"redrawable")
            .map_err(|e| Error::InvalidState(e.to_string()))
    })
    .unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"redrawable");
    assert_eq!(std::fs::read(spare_path(&path)).ok(), spare);
}

#[test]
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn a_reader_waits_out_a_write_and_reads_the_state_that_replaced_its_file() {
    use std::io::{Seek, Write as _};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    let lock = StateLock::acquire(&path, false).unwrap();
    for contents in [&b"one"[..], b"two"] {
        save(&path, &lock, contents).unwrap();
    }
    // A writer with the state's file locked, as a save holds the spare it writes over.
    let mut writer = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    writer.try_lock().unwrap();
    std::thread::scope(|scope| {
        let reader = scope.spawn(|| ephe::files::read_file_bytes_bounded(&path, 1 << 20));
        std::thread::sleep(std::time::Duration::from_millis(100));
        assert!(
            !reader.is_finished(),
            "the reader waits for the writer's lock"
        );
        // Meanwhile the state moved to the other file, and the locked one is written over.
        save(&path, &lock, b"three").unwrap();
        writer.rewind().unwrap();
        writer.write_all(b"torn").unwrap();
        writer.unlock().unwrap();
        assert_eq!(reader.join().unwrap().unwrap(), b"three");
    });
}

#[test]
#[cfg(all(target_os = "linux", target_env = "gnu"))]
fn another_programs_lock_on_a_state_delays_a_reader_by_5_s_at_most() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("run.json");
    std::fs::write(&path, b"the state").unwrap();
    // Held for longer than a reader waits.
    let other = std::fs::OpenOptions::new().write(true).open(&path).unwrap();
    other.try_lock().unwrap();
    let start = std::time::Instant::now();
    let bytes = ephe::files::read_file_bytes_bounded(&path, 1 << 20).unwrap();
    let waited = start.elapsed();
    assert_eq!(bytes, b"the state");
    assert!(
        waited >= std::time::Duration::from_secs(5) && waited < std::time::Duration::from_secs(30),
        "waited {waited:?}"
    );
}
