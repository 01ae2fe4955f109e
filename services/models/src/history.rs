//! The ring buffer of past input rows a window model reads, with a clear "not enough history yet".

use crate::contract::Task;
use crate::model::{PredictError, check_finite};

/// The last `capacity` input rows of a task, oldest first.
#[derive(Debug, Clone)]
pub struct History {
    task: Task,
    channels: usize,
    capacity: usize,
    rows: Vec<f32>,
    /// Index of the oldest row once the buffer is full.
    head: usize,
    len: usize,
}

impl History {
    /// An empty history of `capacity` rows (≥ 1).
    pub fn new(task: Task, capacity: usize) -> Self {
        let channels = task.inputs().len();
        let capacity = capacity.max(1);
        Self {
            task,
            channels,
            capacity,
            rows: vec![0.0; capacity * channels],
            head: 0,
            len: 0,
        }
    }

    /// Appends one row (the task's inputs at one step); a non-finite value is refused and the history
    /// left as it was.
    pub fn push(&mut self, row: &[f32]) -> Result<(), PredictError> {
        if row.len() != self.channels {
            return Err(PredictError::WrongLength {
                expected: self.channels,
                found: row.len(),
            });
        }
        check_finite(self.task, row)?;
        let slot = (self.head + self.len) % self.capacity;
        self.rows[slot * self.channels..(slot + 1) * self.channels].copy_from_slice(row);
        if self.len < self.capacity {
            self.len += 1;
        } else {
            self.head = (self.head + 1) % self.capacity;
        }
        Ok(())
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no row was pushed.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Forgets every row.
    pub fn clear(&mut self) {
        self.len = 0;
        self.head = 0;
    }

    /// The last row, if any.
    pub fn last(&self) -> Option<&[f32]> {
        (self.len > 0).then(|| {
            let slot = (self.head + self.len - 1) % self.capacity;
            &self.rows[slot * self.channels..(slot + 1) * self.channels]
        })
    }

    /// The last `w` rows, oldest first, row-major; `NotReady` until `w` rows arrived.
    pub fn window(&self, w: usize) -> Result<Vec<f32>, PredictError> {
        if w > self.len {
            return Err(PredictError::NotReady {
                have: self.len,
                need: w,
            });
        }
        let mut out = Vec::with_capacity(w * self.channels);
        for k in self.len - w..self.len {
            let slot = (self.head + k) % self.capacity;
            out.extend_from_slice(&self.rows[slot * self.channels..(slot + 1) * self.channels]);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_last_rows_in_order() {
        let mut h = History::new(Task::Hmp, 3);
        assert!(matches!(
            h.window(1),
            Err(PredictError::NotReady { have: 0, need: 1 })
        ));
        for k in 0..5 {
            h.push(&[k as f32, 0.0, 0.0, 1.0]).unwrap();
        }
        let w = h.window(3).unwrap();
        assert_eq!([w[0], w[4], w[8]], [2.0, 3.0, 4.0]);
        assert_eq!(h.last().unwrap()[0], 4.0);
        assert!(matches!(
            h.window(4),
            Err(PredictError::NotReady { have: 3, need: 4 })
        ));
        let e = h.push(&[0.0, f32::NAN, 0.0, 0.0]).unwrap_err();
        assert!(e.to_string().contains("human_vy"), "{e}");
        assert_eq!(
            h.last().unwrap()[0],
            4.0,
            "a refused row leaves the history as it was"
        );
        assert!(matches!(
            h.push(&[0.0]),
            Err(PredictError::WrongLength {
                expected: 4,
                found: 1
            })
        ));
    }
}
