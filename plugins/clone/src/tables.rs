//! The clone's tables in the lake (`training`, `models`) and the views over them, registered here so that
//! `wriggler tables` and `wriggler query` know them.

wriggler_lake::register_table!(
    "training",
    "one row per epoch of model training: step, attempt (UTC start time of that attempt at the step), model, kind, layers, width, epoch, train, validation and test loss, seconds",
    schema = crate::plugins::training_schema,
    added_columns = ["attempt"]
);

wriggler_lake::register_table!(
    "models",
    "one row per trained clone (model/*): step, attempt, architecture, parameters, epochs, test loss, per-point MSE, cosine similarity, net force and torque errors, checkpoint path, parent (the checkpoint a fine-tuned clone started from)",
    schema = crate::plugins::models_schema,
    added_columns = ["attempt", "parent"]
);

/// The rows of each (run, step)'s last attempt in the `training` table: a retried training (after an
/// interrupt) writes its epochs again under a new attempt. Rows written before the table had an attempt
/// column count as one attempt, older than any other.
macro_rules! last_training_attempt {
    () => {
        "SELECT t.* FROM (SELECT *, COALESCE(attempt, '') AS attempt_key FROM training) t \
         JOIN (SELECT run, step, max(COALESCE(attempt, '')) AS last FROM training GROUP BY run, step) a \
         ON t.run = a.run AND t.step = a.step AND t.attempt_key = a.last"
    };
}

wriggler_lake::register_view!(wriggler_lake::View {
    name: "learning_curves",
    description: "one row per epoch of a trained clone's last attempt, with its final metrics: run, step, model, kind, layers, width, epoch, train/validation/test loss, best epoch",
    tables: &["training", "models"],
    query: concat!(
        "SELECT c.run, c.step, c.model, c.kind, c.layers, c.width, c.epoch, c.train_loss, \
         c.validation_loss, c.test_loss, m.best_epoch, m.test_loss AS final_test_loss FROM (",
        last_training_attempt!(),
        ") c LEFT JOIN (SELECT *, COALESCE(attempt, '') AS attempt_key FROM models) m \
         ON c.run = m.run AND c.step = m.step AND c.attempt_key = m.attempt_key \
         ORDER BY c.run, c.step, c.epoch"
    ),
});

wriggler_lake::register_view!(wriggler_lake::View {
    name: "last_training",
    description: "the training table without the epochs of interrupted earlier attempts: one row per epoch of each (run, step)'s last attempt",
    tables: &["training"],
    query: concat!(
        "SELECT * FROM (",
        last_training_attempt!(),
        ") ORDER BY run, step, epoch"
    ),
});

#[cfg(test)]
mod tests {
    use std::sync::Arc;
    use wriggler_lake::arrow::array::Float64Array;
    use wriggler_lake::arrow::datatypes::{DataType as ArrowType, Field, Schema as ArrowSchema};
    use wriggler_lake::arrow::record_batch::RecordBatch;
    use wriggler_lake::polars::prelude::DataType;
    use wriggler_lake::{Lake, sql, str_column};

    /// `training` rows of step `lstm`: one per epoch in `epochs`, under `attempt` (no attempt column for `None`,
    /// as files written before it existed have).
    fn training_rows(attempt: Option<&str>, epochs: &[u64]) -> RecordBatch {
        use wriggler_lake::arrow::array::{ArrayRef, StringArray, UInt64Array};
        let n = epochs.len();
        let mut fields = vec![Field::new("step", ArrowType::Utf8, false)];
        let mut columns: Vec<ArrayRef> = vec![Arc::new(StringArray::from(vec!["lstm"; n]))];
        if let Some(attempt) = attempt {
            fields.push(Field::new("attempt", ArrowType::Utf8, false));
            columns.push(Arc::new(StringArray::from(vec![attempt; n])));
        }
        for name in ["model", "kind"] {
            fields.push(Field::new(name, ArrowType::Utf8, false));
            columns.push(Arc::new(StringArray::from(vec!["lstm"; n])));
        }
        for name in ["layers", "width", "epoch"] {
            fields.push(Field::new(name, ArrowType::UInt64, false));
            columns.push(Arc::new(UInt64Array::from(epochs.to_vec())));
        }
        for name in ["train_loss", "validation_loss", "test_loss"] {
            fields.push(Field::new(name, ArrowType::Float64, false));
            columns.push(Arc::new(Float64Array::from(
                epochs.iter().map(|&e| 1.0 / e as f64).collect::<Vec<_>>(),
            )));
        }
        RecordBatch::try_new(Arc::new(ArrowSchema::new(fields)), columns).unwrap()
    }

    #[test]
    fn the_training_views_keep_only_each_steps_last_attempt() {
        let dir = tempfile::tempdir().unwrap();
        let lake = Lake::open(dir.path()).unwrap();
        let write = |run: &str, name: &str, batch: &RecordBatch| {
            lake.write_table("training", run, 0, name, batch, &[])
                .unwrap();
        };
        // Run r: an interrupted attempt (3 epochs), then the one that finished (2 epochs) and saved the model.
        write(
            "r",
            "a",
            &training_rows(Some("20261217T100000000"), &[1, 2, 3]),
        );
        write(
            "r",
            "b",
            &training_rows(Some("20261217T110000000"), &[1, 2]),
        );
        // Run s: written before the attempt column, one attempt.
        write("s", "a", &training_rows(None, &[1, 2, 3, 4]));
        let model = |attempt: &str, best: u64| {
            use wriggler_lake::arrow::array::{ArrayRef, StringArray, UInt64Array};
            let fields = vec![
                Field::new("step", ArrowType::Utf8, false),
                Field::new("attempt", ArrowType::Utf8, false),
                Field::new("best_epoch", ArrowType::UInt64, false),
                Field::new("test_loss", ArrowType::Float64, false),
            ];
            let columns: Vec<ArrayRef> = vec![
                Arc::new(StringArray::from(vec!["lstm"])),
                Arc::new(StringArray::from(vec![attempt])),
                Arc::new(UInt64Array::from(vec![best])),
                Arc::new(Float64Array::from(vec![0.5])),
            ];
            RecordBatch::try_new(Arc::new(ArrowSchema::new(fields)), columns).unwrap()
        };
        lake.write_table("models", "r", 0, "m", &model("20261217T110000000", 2), &[])
            .unwrap();

        let epochs = |query: &str| {
            let df = sql(&lake, query).unwrap();
            let run = str_column(&df, "run").unwrap();
            let epoch = df.column("epoch").unwrap().cast(&DataType::Int64).unwrap();
            let epoch = epoch.i64().unwrap();
            (0..df.height())
                .map(|i| (run[i].clone().unwrap(), epoch.get(i).unwrap()))
                .collect::<Vec<_>>()
        };
        let want = [("r", 1), ("r", 2), ("s", 1), ("s", 2), ("s", 3), ("s", 4)]
            .map(|(r, e)| (r.to_string(), e))
            .to_vec();
        assert_eq!(epochs("SELECT run, epoch FROM last_training"), want);
        assert_eq!(epochs("SELECT run, epoch FROM learning_curves"), want);
        let best = sql(
            &lake,
            "SELECT best_epoch FROM learning_curves WHERE run = 'r'",
        )
        .unwrap();
        let best = best.column("best_epoch").unwrap().u64().unwrap().clone();
        assert_eq!(best.iter().collect::<Vec<_>>(), [Some(2), Some(2)]);

        // A lake written wholly before the attempt column: its one attempt, and no "column not found".
        let old = tempfile::tempdir().unwrap();
        let old = Lake::open(old.path()).unwrap();
        old.write_table("training", "s", 0, "a", &training_rows(None, &[1, 2]), &[])
            .unwrap();
        let df = sql(&old, "SELECT run, epoch, attempt FROM last_training").unwrap();
        assert_eq!(df.height(), 2);
        assert_eq!(df.column("attempt").unwrap().null_count(), 2);
    }
}
