use std::path::PathBuf;

use nalgebra::{Point3, Vector3};

use super::*;

fn sample() -> Trajectory {
    let pts = vec![
        Point3::new(0.1, -0.2, 0.3),
        Point3::new(0.15, -0.2, 0.3),
        Point3::new(0.5, 0.25, -0.125),
    ];
    let dirs = vec![
        Vector3::new(0.0, 0.0, -1.0),
        Vector3::new(0.3, -0.4, -0.5),
        Vector3::new(-1.0, 0.0, 0.0),
    ];
    Trajectory::new(pts, Some(dirs), vec![0, 0, 3]).unwrap()
}

fn assert_close(a: &Trajectory, b: &Trajectory) {
    assert_eq!(a.len(), b.len());
    assert_eq!(a.stroke_ids(), b.stroke_ids());
    for (p, q) in a.points().iter().zip(b.points()) {
        assert!((p - q).norm() < 1e-12, "{p} vs {q}");
    }
    match (a.directions(), b.directions()) {
        (Some(da), Some(db)) => {
            for (p, q) in da.iter().zip(db) {
                assert!((p.into_inner() - q.into_inner()).norm() < 1e-12);
            }
        }
        (None, None) => {}
        _ => panic!("directions present in one and not the other"),
    }
}

fn file(dir: &tempfile::TempDir, name: &str, content: &[u8]) -> PathBuf {
    let p = dir.path().join(name);
    std::fs::write(&p, content).unwrap();
    p
}

#[test]
fn round_trips_in_every_format() {
    let dir = tempfile::tempdir().unwrap();
    let t = sample();
    for (name, variant) in [
        ("euler.txt", PaintNetVariant::Euler),
        ("dir.txt", PaintNetVariant::Direction),
        ("p.csv", PaintNetVariant::Euler),
        ("p.npy", PaintNetVariant::Euler),
    ] {
        let p = dir.path().join(name);
        write_path(
            &t,
            &p,
            &PathWriteOptions {
                format: None,
                paintnet_variant: variant,
            },
        )
        .unwrap();
        assert_close(&read_path(&p, None).unwrap(), &t);
    }
    let no_dirs = Trajectory::new(t.points().to_vec(), None, t.stroke_ids().to_vec()).unwrap();
    for name in ["nd.csv", "nd.npy"] {
        let p = dir.path().join(name);
        write_path(&no_dirs, &p, &PathWriteOptions::default()).unwrap();
        assert_close(&read_path(&p, None).unwrap(), &no_dirs);
    }
    let e = write_path(
        &no_dirs,
        &dir.path().join("nd.txt"),
        &PathWriteOptions::default(),
    )
    .unwrap_err();
    assert!(e.to_string().contains("needs spray directions"), "{e}");
}

#[test]
fn a_speed_plan_round_trips_in_csv_only() {
    let dir = tempfile::tempdir().unwrap();
    let t = sample().with_speed_scales(Some(vec![1.0, 0.625, 1.25])).unwrap();
    let p = dir.path().join("planned.csv");
    write_path(&t, &p, &PathWriteOptions::default()).unwrap();
    let back = read_path(&p, None).unwrap();
    assert_close(&back, &t);
    assert_eq!(back.speed_scales(), t.speed_scales());
    for name in ["planned.txt", "planned.npy"] {
        let e = write_path(&t, &dir.path().join(name), &PathWriteOptions::default()).unwrap_err();
        assert!(e.to_string().contains("only CSV"), "{e}");
    }
    let e = error("slow.csv", b"x,y,z,speed_scale\n1,2,3,1\n1,2,4,-0.5\n");
    assert!(e.contains("pose 1") && e.contains("speed scale -0.5"), "{e}");
}

#[test]
fn flow_scales_round_trip_in_csv_one_per_stroke() {
    let dir = tempfile::tempdir().unwrap();
    let t = sample();
    let flows = t.strokes().iter().flat_map(|r| std::iter::repeat_n(0.5 + 0.1 * r.start as f64, r.len())).collect();
    let t = t.with_flow_scales(Some(flows)).unwrap();
    let p = dir.path().join("thinned.csv");
    write_path(&t, &p, &PathWriteOptions::default()).unwrap();
    let back = read_path(&p, None).unwrap();
    assert_eq!(back.flow_scales(), t.flow_scales());
    assert_eq!(back.speed_scales(), None);
    let e = write_path(&t, &dir.path().join("thinned.npy"), &PathWriteOptions::default()).unwrap_err();
    assert!(e.to_string().contains("only CSV"), "{e}");
    let e = error("flow.csv", b"x,y,z,stroke,flow_scale\n1,2,3,0,1\n1,2,4,0,0.5\n");
    assert!(e.contains("flow.csv") && e.contains("pose 1") && e.contains("set per stroke"), "{e}");
}

#[test]
fn paintnet_euler_file_in_millimetres() {
    let dir = tempfile::tempdir().unwrap();
    let p = file(
        &dir,
        "trajectory.txt",
        b"X;Y;Z;A;B;C;strokeId\n1000;0;-500;0;90;0;0\n1100;0;-500;90;0;90;1\n",
    );
    let t = read_path(&p, None).unwrap();
    assert_eq!(t.points()[0], Point3::new(1.0, 0.0, -0.5));
    let d = t.directions().unwrap();
    assert!((d[0].into_inner() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    assert!((d[1].into_inner() - Vector3::new(0.0, 0.0, 1.0)).norm() < 1e-12);
    assert_eq!(t.stroke_ids(), &[0, 1]);
}

#[test]
fn csv_columns_in_any_order_without_stroke() {
    let dir = tempfile::tempdir().unwrap();
    let p = file(&dir, "p.csv", b"z, y, x\n3,2,1\n6,5,4\n");
    let t = read_path(&p, None).unwrap();
    assert_eq!(t.points()[1], Point3::new(4.0, 5.0, 6.0));
    assert_eq!(t.stroke_ids(), &[0, 0]);
    assert!(t.directions().is_none());
}

fn error(name: &str, content: &[u8]) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = file(&dir, name, content);
    let e = read_path(&p, None).unwrap_err().to_string();
    assert!(e.contains(name), "the error names the file: {e}");
    e
}

#[test]
fn bad_paths_give_located_errors() {
    let e = error(
        "cols.txt",
        b"X;Y;Z;A;B;C;strokeId\n1;2;3;0;0;0;0\n1;2;3;0;0;0\n",
    );
    assert!(e.contains("cols.txt:3") && e.contains("found 6"), "{e}");
    let e = error("cols.csv", b"x,y,z\n1,2,3\n1,2\n");
    assert!(e.contains("cols.csv:3") && e.contains("found 2"), "{e}");
    assert!(error("head.txt", b"X;Y;Z;A;B;C;strokeId\n").contains("no poses"));
    assert!(error("head.csv", b"x,y,z,stroke\n\n").contains("no poses"));
    assert!(error("empty.txt", b"").contains("empty"));
    assert!(error("hdr.txt", b"1;2;3;4;5;6;0\n").contains("hdr.txt:1"));
    let e = error("nan.txt", b"X;Y;Z;A;B;C;strokeId\n1;nan;3;0;0;0;0\n");
    assert!(e.contains("nan.txt:2") && e.contains("not finite"), "{e}");
    let e = error("word.csv", b"x,y,z\n1,two,3\n");
    assert!(e.contains("word.csv:2") && e.contains("'two'"), "{e}");
    let e = error("inf.csv", b"x,y,z\n1,inf,3\n");
    assert!(e.contains("inf.csv:2") && e.contains("not finite"), "{e}");
    assert!(error("stroke.txt", b"X;Y;Z;A;B;C;strokeId\n1;2;3;0;0;0;-1\n").contains("stroke id"));
    assert!(
        error("zero.txt", b"X;Y;Z;W1;W2;W3;strokeId\n1;2;3;0;0;0;0\n").contains("spray direction")
    );
    assert!(error("partial.csv", b"x,y,z,dx\n1,2,3,4\n").contains("dx, dy, dz"));
    assert!(error("bad.npy", b"\x93NUMPY garbage").contains("invalid NPY"));
    // A header whose shape multiplies past usize (issue 15: it aborted with a capacity overflow).
    let header = "{'descr': '<f8', 'fortran_order': False, 'shape': (4611686018427387904, 6), }";
    let mut npy = b"\x93NUMPY\x01\x00".to_vec();
    let padded = format!("{header:<117}\n");
    npy.extend_from_slice(&(padded.len() as u16).to_le_bytes());
    npy.extend_from_slice(padded.as_bytes());
    let e = error("huge.npy", &npy);
    assert!(e.contains("needs more data"), "{e}");
    assert!(error("path.json", b"{}").contains("unknown path format"));
    let e = read_path(std::path::Path::new("/nonexistent/trajectory.txt"), None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/trajectory.txt"), "{e}");
}
