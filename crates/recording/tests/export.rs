#![allow(clippy::unwrap_used, clippy::expect_used)]
//! CSV and Parquet tables read back and compared with the dataset.

use parquet::file::reader::{FileReader, SerializedFileReader};
use parquet::record::Field;
use recording::synth::{SynthConfig, SynthRig, write_any};
use recording::*;

fn dataset(dir: &std::path::Path) -> Dataset {
    let path = dir.join("rec,1.mcap");
    let mut w = RecordingWriter::create(&path, &RecordingInfo::default(), WriterOptions::default())
        .unwrap();
    for m in SynthRig::new(SynthConfig {
        duration_s: 6.0,
        strain_hz: 100.0,
        cycle_s: 3.0,
        ..Default::default()
    }) {
        write_any(&mut w, &m).unwrap();
    }
    w.finish().unwrap();
    build_dataset(&[&path], DatasetOptions::default(), Box::new(TruthLocation))
        .unwrap()
        .into_result()
        .unwrap()
}

fn same_f64(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

#[test]
fn csv_roundtrips() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dataset(dir.path());
    let tau = clf_infer::targets::dataset_targets(
        &clf_infer::Regions::default(),
        2.65,
        &ds.contact,
        &ds.force_n,
        &ds.location_mm,
    )
    .unwrap();
    let targets = TargetColumns {
        regions: 64,
        values: &tau,
    };
    let csv = dir.path().join("d.csv");
    write_csv(&ds, &csv, Some(targets)).unwrap();
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(header.len(), 10 + 263 + 64);
    assert_eq!(&header[..3], &["recording", "source", "time_ns"]);
    assert_eq!(header[10], "strain_0");
    assert_eq!(header[10 + 263], "target_0");
    let mut n = 0;
    for (i, line) in lines.enumerate() {
        // The file name has a comma, so it is quoted.
        let (first, rest) = line.split_once(",\"rec,1.mcap\",").unwrap();
        assert_eq!(first, "0");
        let f: Vec<&str> = rest.split(',').collect();
        assert_eq!(f[0].parse::<u64>().unwrap(), ds.time_ns[i]);
        assert_eq!(f[2], ds.test_id[i]);
        assert!(same_f64(f[4].parse().unwrap(), ds.motor_mm[i]));
        assert!(same_f64(f[5].parse().unwrap(), ds.force_n[i]));
        assert_eq!(f[6] == "1", ds.contact[i]);
        assert!(same_f64(f[7].parse().unwrap(), ds.location_mm[i]));
        let strain: Vec<f32> = f[8..8 + 263].iter().map(|v| v.parse().unwrap()).collect();
        assert_eq!(strain.as_slice(), ds.strain_row(i).unwrap());
        let t: Vec<f32> = f[8 + 263..].iter().map(|v| v.parse().unwrap()).collect();
        assert_eq!(t.len(), 64);
        assert!(
            t.iter()
                .zip(&tau[i * 64..(i + 1) * 64])
                .all(|(a, b)| a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()))
        );
        n += 1;
    }
    assert_eq!(n, ds.len());
}

#[test]
fn parquet_roundtrips() {
    let dir = tempfile::tempdir().unwrap();
    let ds = dataset(dir.path());
    let pq = dir.path().join("d.parquet");
    write_parquet(&ds, &pq, None).unwrap();
    let reader = SerializedFileReader::new(std::fs::File::open(&pq).unwrap()).unwrap();
    assert_eq!(
        reader.metadata().file_metadata().num_rows() as usize,
        ds.len()
    );
    let fields = reader
        .metadata()
        .file_metadata()
        .schema_descr()
        .num_columns();
    assert_eq!(fields, 10 + 263);
    for (i, row) in reader.get_row_iter(None).unwrap().enumerate() {
        let row = row.unwrap();
        let cols: Vec<(&String, &Field)> = row.get_column_iter().collect();
        assert_eq!(
            cols[2],
            (&"time_ns".to_string(), &Field::Long(ds.time_ns[i] as i64))
        );
        assert_eq!(cols[1].1, &Field::Str("rec,1.mcap".into()));
        assert_eq!(cols[4].1, &Field::Str(ds.test_id[i].clone()));
        assert_eq!(cols[8].1, &Field::Bool(ds.contact[i]));
        match cols[9].1 {
            Field::Double(v) => assert!(same_f64(*v, ds.location_mm[i])),
            f => panic!("{f:?}"),
        }
        let strain: Vec<f32> = cols[10..]
            .iter()
            .map(|(_, f)| match f {
                Field::Float(v) => *v,
                f => panic!("{f:?}"),
            })
            .collect();
        assert_eq!(strain.as_slice(), ds.strain_row(i).unwrap());
    }
}

#[test]
fn ragged_dataset_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut ds = dataset(dir.path());
    ds.force_n.pop();
    let err = write_csv(&ds, dir.path().join("x.csv"), None).unwrap_err();
    assert!(
        matches!(
            err,
            RecordingError::RaggedDataset {
                column: "force_n",
                ..
            }
        ),
        "{err}"
    );
}
