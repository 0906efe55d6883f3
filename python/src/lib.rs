//! `firefleet._core`: the native half of the Python package (`docs/learning.md`).
//!
//! Thin: every decision is in `firefleet_supervisor::env` (the environment over the
//! in-process run) and `firefleet_agent::learn` (the observation encoding). Arrays cross as
//! buffers (NumPy arrays, written in place), never as per-agent Python objects, and the GIL
//! is released while worlds step.

use std::path::Path;

use firefleet_agent::controller::{Observation, Tank};
use firefleet_agent::learn::{self, Encoding, OBS_LEN};
use firefleet_common::{CellIndex, FrontEllipse, Scenario, VehicleState};
use firefleet_supervisor::env::{Env, EnvError, Reward, StepOut, VecEnv};
use firefleet_world::faults::FaultPlan;
use pyo3::buffer::PyBuffer;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

fn err(e: EnvError) -> PyErr {
    match e {
        EnvError::Over => PyRuntimeError::new_err(e.to_string()),
        e => PyValueError::new_err(e.to_string()),
    }
}

/// A preset name, or the path of a scenario file (its files relative to it).
fn load_scenario(scenario: &str) -> PyResult<Scenario> {
    let p = Path::new(scenario);
    let r = if p.exists() || scenario.ends_with(".toml") {
        Scenario::from_file(p)
    } else {
        Scenario::preset(scenario)
    };
    r.map_err(|e| PyValueError::new_err(e.to_string()))
}

#[allow(clippy::too_many_arguments)]
fn make_env(
    scenario: &str,
    agents: Option<usize>,
    duration_s: Option<f64>,
    faults: Option<&str>,
    reward: Reward,
) -> PyResult<Env> {
    let mut sc = load_scenario(scenario)?;
    if let Some(n) = agents {
        sc.agents = n;
    }
    if let Some(d) = duration_s {
        sc.duration_s = d;
    }
    let plan = match faults {
        Some(f) => {
            FaultPlan::from_file(Path::new(f)).map_err(|e| PyValueError::new_err(e.to_string()))?
        }
        None => FaultPlan::default(),
    };
    Env::new(sc, plan, reward).map_err(err)
}

fn vec_of<T: pyo3::buffer::Element + Copy>(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    what: &str,
) -> PyResult<Vec<T>> {
    let b = PyBuffer::<T>::get(obj).map_err(|e| {
        PyValueError::new_err(format!(
            "{what}: a contiguous array of the right dtype ({e})"
        ))
    })?;
    b.to_vec(py)
}

fn write_into<T: pyo3::buffer::Element + Copy>(
    py: Python<'_>,
    obj: &Bound<'_, PyAny>,
    what: &str,
    data: &[T],
) -> PyResult<()> {
    let b = PyBuffer::<T>::get(obj).map_err(|e| {
        PyValueError::new_err(format!("{what}: a writable array of the right dtype ({e})"))
    })?;
    if b.item_count() != data.len() {
        return Err(PyValueError::new_err(format!(
            "{what}: room for {} values, {} to write",
            b.item_count(),
            data.len()
        )));
    }
    b.copy_from_slice(py, data)
}

fn reward_of(
    per_affected_cell: Option<f64>,
    per_suppressant_cell: Option<f64>,
    per_s: Option<f64>,
    fire_out: Option<f64>,
    per_front_m_s: Option<f64>,
) -> Reward {
    let d = Reward::default();
    Reward {
        per_affected_cell: per_affected_cell.unwrap_or(d.per_affected_cell),
        per_suppressant_cell: per_suppressant_cell.unwrap_or(d.per_suppressant_cell),
        per_s: per_s.unwrap_or(d.per_s),
        fire_out: fire_out.unwrap_or(d.fire_out),
        per_front_m_s: per_front_m_s.unwrap_or(d.per_front_m_s),
    }
}

/// A pyclass must be shareable between threads; an environment is only sendable: each
/// class holds its state behind a lock (uncontended: Python calls in one at a time).
struct Locked<T>(std::sync::Mutex<T>);

impl<T> Locked<T> {
    fn new(t: T) -> Self {
        Locked(std::sync::Mutex::new(t))
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, T> {
        self.0.lock().unwrap_or_else(|p| p.into_inner())
    }
}

/// What `summary.json` would say of an episode, as JSON.
fn outcome_json(env: &Env) -> PyResult<Option<String>> {
    env.outcome()
        .map(|o| serde_json::to_string(&o))
        .transpose()
        .map_err(|e| PyValueError::new_err(e.to_string()))
}

/// One environment: `reset(seed)`, `observe(out)`, `step(actions)`.
#[pyclass(module = "firefleet._core")]
struct CoreEnv {
    inner: Locked<EnvState>,
}

struct EnvState {
    env: Env,
    obs: Vec<f32>,
}

impl CoreEnv {
    fn lock(&self) -> std::sync::MutexGuard<'_, EnvState> {
        self.inner.lock()
    }
}

#[pymethods]
impl CoreEnv {
    #[new]
    #[pyo3(signature = (scenario, agents=None, duration_s=None, faults=None, per_affected_cell=None, per_suppressant_cell=None, per_s=None, fire_out=None, per_front_m_s=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        scenario: &str,
        agents: Option<usize>,
        duration_s: Option<f64>,
        faults: Option<&str>,
        per_affected_cell: Option<f64>,
        per_suppressant_cell: Option<f64>,
        per_s: Option<f64>,
        fire_out: Option<f64>,
        per_front_m_s: Option<f64>,
    ) -> PyResult<Self> {
        let reward = reward_of(
            per_affected_cell,
            per_suppressant_cell,
            per_s,
            fire_out,
            per_front_m_s,
        );
        Ok(CoreEnv {
            inner: Locked::new(EnvState {
                env: make_env(scenario, agents, duration_s, faults, reward)?,
                obs: Vec::new(),
            }),
        })
    }

    #[getter]
    fn agents(&self) -> usize {
        self.lock().env.agents()
    }

    #[getter]
    fn action_limit_mps2(&self) -> f64 {
        self.lock().env.action_limit_mps2()
    }

    /// The resolved scenario as JSON (what an agent process receives in its config).
    fn scenario_json(&self) -> PyResult<String> {
        serde_json::to_string(self.lock().env.scenario())
            .map_err(|e| PyValueError::new_err(e.to_string()))
    }

    fn reset(&self, py: Python<'_>, seed: u64) -> PyResult<()> {
        let mut st = self.lock();
        let env = &mut st.env;
        py.detach(|| env.reset(seed)).map_err(err)
    }

    /// Writes every agent's observation into `out` (float32, agents × OBS_LEN).
    fn observe(&self, py: Python<'_>, out: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut st = self.lock();
        let n = st.env.agents() * OBS_LEN;
        let EnvState { env, obs } = &mut *st;
        obs.resize(n, 0.0);
        py.detach(|| env.observe(obs)).map_err(err)?;
        write_into(py, out, "out", obs)
    }

    /// Flies the open tick with `actions` (float32, agents × 2, m/s²); returns
    /// (reward, terminated, truncated).
    fn step(&self, py: Python<'_>, actions: &Bound<'_, PyAny>) -> PyResult<(f64, bool, bool)> {
        let a: Vec<f32> = vec_of(py, actions, "actions")?;
        let mut st = self.lock();
        let env = &mut st.env;
        let s: StepOut = py.detach(|| env.step(&a)).map_err(err)?;
        Ok((s.reward, s.terminated, s.truncated))
    }

    /// Per agent: flown by its policy (False: by the failsafe).
    fn alive(&self) -> Vec<bool> {
        self.lock().env.alive().to_vec()
    }

    /// Makes the built-in law `name` the teacher (from the next reset).
    fn set_expert(&self, name: &str) -> PyResult<()> {
        self.lock().env.set_expert(name).map_err(err)
    }

    /// The teacher's commands for the open tick into `out` (float32, agents × 2).
    fn expert(&self, py: Python<'_>, out: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut st = self.lock();
        let mut u = vec![0f32; 2 * st.env.agents()];
        let env = &mut st.env;
        py.detach(|| env.expert(&mut u)).map_err(err)?;
        write_into(py, out, "out", &u)
    }

    #[getter]
    fn tick(&self) -> u64 {
        self.lock().env.tick()
    }

    #[getter]
    fn is_over(&self) -> bool {
        self.lock().env.is_over()
    }

    /// `summary.json`'s `trajectory_sha256` of the episode so far.
    fn trajectory_sha256(&self) -> Option<String> {
        self.lock().env.trajectory_sha256()
    }

    /// What `summary.json` would say of the episode, as JSON.
    fn outcome_json(&self) -> PyResult<Option<String>> {
        outcome_json(&self.lock().env)
    }
}

/// n environments stepped together on Rust threads, the GIL released.
#[pyclass(module = "firefleet._core")]
struct CoreVecEnv {
    inner: Locked<VecState>,
}

struct VecState {
    v: VecEnv,
    obs: Vec<f32>,
}

impl CoreVecEnv {
    fn lock(&self) -> std::sync::MutexGuard<'_, VecState> {
        self.inner.lock()
    }
}

#[pymethods]
impl CoreVecEnv {
    #[new]
    #[pyo3(signature = (n, scenario, agents=None, duration_s=None, faults=None, threads=None, per_affected_cell=None, per_suppressant_cell=None, per_s=None, fire_out=None, per_front_m_s=None))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n: usize,
        scenario: &str,
        agents: Option<usize>,
        duration_s: Option<f64>,
        faults: Option<&str>,
        threads: Option<usize>,
        per_affected_cell: Option<f64>,
        per_suppressant_cell: Option<f64>,
        per_s: Option<f64>,
        fire_out: Option<f64>,
        per_front_m_s: Option<f64>,
    ) -> PyResult<Self> {
        if !(1..=4096).contains(&n) {
            return Err(PyValueError::new_err(format!(
                "n = {n}: between 1 and 4096 environments"
            )));
        }
        let reward = reward_of(
            per_affected_cell,
            per_suppressant_cell,
            per_s,
            fire_out,
            per_front_m_s,
        );
        let first = make_env(scenario, agents, duration_s, faults, reward)?;
        let mut envs = vec![];
        for _ in 1..n {
            envs.push(make_env(scenario, agents, duration_s, faults, reward)?);
        }
        envs.insert(0, first);
        let threads =
            threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |p| p.get()));
        Ok(CoreVecEnv {
            inner: Locked::new(VecState {
                v: VecEnv::new(envs, threads.clamp(1, 256)).map_err(err)?,
                obs: Vec::new(),
            }),
        })
    }

    #[getter]
    fn n(&self) -> usize {
        self.lock().v.envs.len()
    }

    #[getter]
    fn agents(&self) -> usize {
        self.lock().v.agents()
    }

    #[getter]
    fn action_limit_mps2(&self) -> f64 {
        self.lock().v.envs[0].action_limit_mps2()
    }

    fn reset(&self, py: Python<'_>, seeds: Vec<u64>) -> PyResult<()> {
        let mut st = self.lock();
        let v = &mut st.v;
        py.detach(|| v.reset(&seeds)).map_err(err)
    }

    /// Writes every environment's observations into `out` (float32, n × agents × OBS_LEN).
    fn observe(&self, py: Python<'_>, out: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut st = self.lock();
        let n = st.v.envs.len() * st.v.agents() * OBS_LEN;
        let VecState { v, obs } = &mut *st;
        obs.resize(n, 0.0);
        py.detach(|| v.observe(obs)).map_err(err)?;
        write_into(py, out, "out", obs)
    }

    /// Steps every environment (actions float32, n × agents × 2) and writes its reward
    /// (float64, n), terminated and truncated (uint8, n) into the given arrays. An
    /// environment whose episode is over stays over (reward 0) until it is reset.
    fn step(
        &self,
        py: Python<'_>,
        actions: &Bound<'_, PyAny>,
        rewards: &Bound<'_, PyAny>,
        terminated: &Bound<'_, PyAny>,
        truncated: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let a: Vec<f32> = vec_of(py, actions, "actions")?;
        let mut st = self.lock();
        let v = &mut st.v;
        let out = py.detach(|| v.step(&a)).map_err(err)?;
        let r: Vec<f64> = out.iter().map(|s| s.reward).collect();
        let te: Vec<u8> = out.iter().map(|s| s.terminated as u8).collect();
        let tr: Vec<u8> = out.iter().map(|s| s.truncated as u8).collect();
        write_into(py, rewards, "rewards", &r)?;
        write_into(py, terminated, "terminated", &te)?;
        write_into(py, truncated, "truncated", &tr)
    }

    /// Makes the built-in law `name` every environment's teacher (from the next reset).
    fn set_expert(&self, name: &str) -> PyResult<()> {
        let mut st = self.lock();
        for e in &mut st.v.envs {
            e.set_expert(name).map_err(err)?;
        }
        Ok(())
    }

    /// Every environment's teacher commands for its open tick (float32, n × agents × 2;
    /// zeros for an environment whose episode is over).
    fn expert(&self, py: Python<'_>, out: &Bound<'_, PyAny>) -> PyResult<()> {
        let mut st = self.lock();
        let per = 2 * st.v.agents();
        let mut u = vec![0f32; per * st.v.envs.len()];
        let envs = &mut st.v.envs;
        py.detach(|| {
            envs.iter_mut()
                .zip(u.chunks_exact_mut(per))
                .filter(|(e, _)| !e.is_over())
                .try_for_each(|(e, o)| e.expert(o))
        })
        .map_err(err)?;
        write_into(py, out, "out", &u)
    }

    /// Per environment: its trajectory hash so far.
    fn trajectory_sha256(&self) -> Vec<Option<String>> {
        self.lock()
            .v
            .envs
            .iter()
            .map(|e| e.trajectory_sha256())
            .collect()
    }

    /// Per environment: what `summary.json` would say of its episode, as JSON.
    fn outcome_json(&self) -> PyResult<Vec<Option<String>>> {
        self.lock().v.envs.iter().map(outcome_json).collect()
    }
}

/// The encoding an agent process uses to turn its broadcast into the vector a policy saw in
/// training (`examples/python/policy_agent.py`): the environment's own function.
#[pyclass(module = "firefleet._core")]
struct Encoder {
    enc: Encoding,
    sc: Scenario,
}

#[pymethods]
impl Encoder {
    /// From the resolved scenario as JSON (the agent config's `scenario`).
    #[new]
    fn new(scenario_json: &str) -> PyResult<Self> {
        let sc: Scenario = serde_json::from_str(scenario_json)
            .map_err(|e| PyValueError::new_err(format!("scenario: {e}")))?;
        Ok(Encoder {
            enc: Encoding::new(&sc),
            sc,
        })
    }

    /// Agent `id`'s observation vector into `out` (float32, OBS_LEN). `vehicles` float64
    /// (N × 7: x, y, vx, vy, heading, speed, omega as heard), `alive` uint8 (N),
    /// `age_ticks` uint32 (N), `cells` uint32 (M × 2: the sensed burning cells' ix, iy),
    /// the tank (left, capacity; capacity 0 = unlimited).
    #[allow(clippy::too_many_arguments)]
    fn encode(
        &self,
        py: Python<'_>,
        id: usize,
        tick: u64,
        sim_time_s: f64,
        vehicles: &Bound<'_, PyAny>,
        alive: &Bound<'_, PyAny>,
        age_ticks: &Bound<'_, PyAny>,
        cells: &Bound<'_, PyAny>,
        tank_left_cells: u32,
        tank_capacity_cells: u32,
        out: &Bound<'_, PyAny>,
    ) -> PyResult<()> {
        let vs: Vec<f64> = vec_of(py, vehicles, "vehicles")?;
        let alive: Vec<bool> = vec_of::<u8>(py, alive, "alive")?
            .into_iter()
            .map(|a| a != 0)
            .collect();
        let ages: Vec<u32> = vec_of(py, age_ticks, "age_ticks")?;
        let cells: Vec<u32> = vec_of(py, cells, "cells")?;
        let n = alive.len();
        if vs.len() != 7 * n || ages.len() != n || id >= n || !cells.len().is_multiple_of(2) {
            return Err(PyValueError::new_err(format!(
                "encode: {} vehicle values, {n} alive flags, {} ages, {} cell values, id {id}: \
                 expected N × 7, N, N, M × 2 and id < N",
                vs.len(),
                ages.len(),
                cells.len()
            )));
        }
        let vehicles: Vec<VehicleState> = vs
            .chunks_exact(7)
            .map(|v| VehicleState {
                x_m: v[0],
                y_m: v[1],
                vx_mps: v[2],
                vy_mps: v[3],
                heading_rad: v[4],
                speed_mps: v[5],
                omega_radps: v[6],
            })
            .collect();
        let burning: Vec<CellIndex> = cells
            .chunks_exact(2)
            .map(|c| CellIndex { ix: c[0], iy: c[1] })
            .collect();
        let obs = Observation {
            id,
            tick,
            sim_time_s,
            vehicles: &vehicles,
            alive: &alive,
            age_ticks: &ages,
            front: FrontEllipse::default(),
            burning: &burning,
            cell_m: self.sc.terrain.cell_m,
            far_field: None,
            tank: (tank_capacity_cells > 0).then_some(Tank {
                left_cells: tank_left_cells,
                capacity_cells: tank_capacity_cells,
            }),
            bases: &self.sc.bases,
        };
        let mut v = vec![0f32; OBS_LEN];
        self.enc.encode(&obs, &mut v);
        write_into(py, out, "out", &v)
    }
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<CoreEnv>()?;
    m.add_class::<CoreVecEnv>()?;
    m.add_class::<Encoder>()?;
    m.add("OBS_LEN", OBS_LEN)?;
    m.add("NEIGHBOURS", learn::NEIGHBOURS)?;
    m.add("NEIGHBOUR_LEN", learn::NEIGHBOUR_LEN)?;
    m.add("FIRE_BINS", learn::FIRE_BINS)?;
    m.add("OWN_LEN", learn::OWN_LEN)?;
    m.add("NEIGHBOURS_AT", learn::NEIGHBOURS_AT)?;
    m.add("FIRE_MAP_AT", learn::FIRE_MAP_AT)?;
    m.add("FIRE_EXTRA_AT", learn::FIRE_EXTRA_AT)?;
    m.add("BASE_AT", learn::BASE_AT)?;
    Ok(())
}
