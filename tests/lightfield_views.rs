//! Broken view folders (tests/common/broken_views.rs) through
//! `lightfield::views::discover` and `read_views`: each gives one clear
//! one-line error naming the file or folder at fault, never a panic.

#[path = "common/broken_views.rs"]
mod broken_views;

use l3d_hdr::io::ReadOptions;
use l3d_hdr::lightfield::views::{discover, read_views, ViewsOptions};

#[test]
fn every_broken_view_set_gives_a_one_line_error_naming_the_culprit() {
    let d = tempfile::tempdir().unwrap();
    let sets = broken_views::write_all(d.path());
    assert!(sets.len() >= 10, "{} sets", sets.len());
    for set in sets {
        let mut opts = ViewsOptions::default();
        opts.grid = set.grid;
        let result = std::panic::catch_unwind(|| {
            discover(&set.input, &opts)
                .map(|files| (files.clone(), read_views(&files, &ReadOptions::default())))
        });
        let err = match result {
            Err(_) => panic!("{}: panicked", set.name),
            Ok(Err(e)) => {
                assert!(
                    set.fails_in_discovery,
                    "{}: discovery failed: {e}",
                    set.name
                );
                e
            }
            Ok(Ok((files, read))) => {
                assert!(
                    !set.fails_in_discovery,
                    "{}: discovery found {:?}",
                    set.name, files.paths
                );
                match read {
                    Err(e) => e,
                    Ok(_) => panic!("{}: read every view", set.name),
                }
            }
        };
        let m = err.to_string();
        eprintln!("{}: {m}", set.name);
        assert_eq!(m.lines().count(), 1, "{}: {m:?}", set.name);
        assert!(
            m.contains(&set.culprit.display().to_string()),
            "{}: names {}? {m}",
            set.name,
            set.culprit.display()
        );
        assert!(
            m.contains(set.reason),
            "{}: '{}'? {m}",
            set.name,
            set.reason
        );
        assert_eq!(err.exit_code(), 3, "{}: a bad input: {m}", set.name);
    }
}

/// A sound HCI folder from the same generator reads: the broken ones break
/// one thing each.
#[test]
fn a_good_hci_folder_reads() {
    let d = tempfile::tempdir().unwrap();
    let hci = d.path().join("hci");
    std::fs::create_dir_all(&hci).unwrap();
    for k in 0..9 {
        image::RgbImage::new(4, 3)
            .save_with_format(
                hci.join(format!("input_Cam{k:03}.png")),
                image::ImageFormat::Png,
            )
            .unwrap();
    }
    std::fs::write(
        hci.join("parameters.cfg"),
        broken_views::hci_parameters(3, 4, 3),
    )
    .unwrap();
    let files = discover(&hci, &ViewsOptions::default()).unwrap();
    assert_eq!(files.views_per_axis, 3);
    assert_eq!(files.hci.as_ref().unwrap().num_cams, [3, 3]);
    assert_eq!(
        read_views(&files, &ReadOptions::default()).unwrap().len(),
        9
    );
}
