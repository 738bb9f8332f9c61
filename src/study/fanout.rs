//! TEMPORARY shim (replaced by the real fan-out module at merge): every study is one
//! whole task.
use serde::{Deserialize, Serialize};

use crate::error::StudyError;
use crate::spec::StudySpec;
use crate::study::RunContext;

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(tag = "task", rename_all = "snake_case")]
pub enum Task {
    Point { variant: Variant, speed: usize },
    Whole,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    Base,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskOutput {
    Whole(serde_json::Value),
}

pub trait Executor: Sync {
    fn execute(&self, tasks: Vec<Task>, ctx: &RunContext) -> Result<Vec<TaskOutput>, StudyError>;
}

pub fn task_simulations(spec: &StudySpec, task: &Task) -> u64 {
    match task {
        Task::Whole => spec.total_simulations(),
        Task::Point { .. } => 1,
    }
}

pub fn run_task(spec: &StudySpec, _task: &Task, ctx: &RunContext) -> Result<TaskOutput, StudyError> {
    super::run(spec, ctx).map(TaskOutput::Whole)
}
