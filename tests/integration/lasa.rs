//! Integration tests of the `lasa` crate on the real dataset files (fetched on first use into
//! `$KDMP_DATA_DIR`, else `<workspace>/datasets/lasa`).

use lasa::{is_multi_model, single_stroke_names, Lasa, SHAPE_NAMES};

fn open() -> Lasa {
    match Lasa::open_default() {
        Ok(l) => l,
        Err(e) => panic!("the LASA dataset must be available for these tests:\n{e}"),
    }
}

#[test]
fn all_30_shapes_parse_with_7_demos_of_2x1000_ending_at_the_origin() {
    let lasa = open();
    let shapes = lasa.all().unwrap();
    assert_eq!(shapes.len(), 30);
    for (shape, name) in shapes.iter().zip(SHAPE_NAMES) {
        assert_eq!(shape.name, name);
        assert_eq!(shape.demos.len(), 7, "{name}");
        for (i, d) in shape.demos.iter().enumerate() {
            let what = format!("{name} demo {}", i + 1);
            assert_eq!((d.pos.nrows(), d.pos.ncols()), (2, 1000), "{what} pos");
            assert_eq!((d.vel.nrows(), d.vel.ncols()), (2, 1000), "{what} vel");
            assert_eq!((d.acc.nrows(), d.acc.ncols()), (2, 1000), "{what} acc");
            assert_eq!(d.t.len(), 1000, "{what} t");
            assert!(d.dt > 0.0, "{what} dt = {}", d.dt);
            // Every LASA demonstration ends at the target, the origin.
            let (x, y) = (d.pos[(0, 999)], d.pos[(1, 999)]);
            assert!(
                x.abs() <= 1e-9 && y.abs() <= 1e-9,
                "{what} ends at ({x}, {y})"
            );
        }
    }
}

#[test]
fn angle_demo_1_starts_where_scipy_says() {
    // Source: Angle.mat from the dataset, demos{1}.pos(:,1) as read by scipy.io.loadmat
    // (-43.79310345, -3.10344828), given to 8 decimals.
    let angle = open().shape("Angle").unwrap();
    let p = &angle.demos[0].pos;
    assert!(
        (p[(0, 0)] - -43.793_103_45).abs() < 1e-8,
        "x0 = {}",
        p[(0, 0)]
    );
    assert!(
        (p[(1, 0)] - -3.103_448_28).abs() < 1e-8,
        "y0 = {}",
        p[(1, 0)]
    );
}

#[test]
fn split_is_26_single_stroke_plus_4_multi_model() {
    let lasa = open();
    let single = lasa.single_stroke().unwrap();
    assert_eq!(single.len(), 26);
    let names: Vec<&str> = single.iter().map(|s| s.name.as_str()).collect();
    assert_eq!(names, single_stroke_names());
    assert!(single.iter().all(|s| !s.is_multi_model()));
    let multi: Vec<&str> = SHAPE_NAMES
        .iter()
        .copied()
        .filter(|n| is_multi_model(n))
        .collect();
    assert_eq!(
        multi,
        [
            "Multi_Models_1",
            "Multi_Models_2",
            "Multi_Models_3",
            "Multi_Models_4"
        ]
    );
    for n in multi {
        assert!(lasa.shape(n).unwrap().is_multi_model());
    }
}

#[test]
fn a_second_open_uses_no_network() {
    let lasa = open();
    let again = Lasa::open_with(
        lasa.dir(),
        &lasa::OpenOptions {
            routes: Vec::new(),
            on_corrupt: lasa::OnCorrupt::Error,
        },
    )
    .unwrap();
    assert!(again.fetch_report().route.is_none());
    assert_eq!(again.fetch_report().already_present, 30);
}
