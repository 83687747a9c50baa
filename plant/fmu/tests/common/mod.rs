//! Drives the FMU through its C functions, as an importer does.

#![allow(dead_code)]

use std::ffi::{c_char, c_void, CStr, CString};
use std::sync::Mutex;

use hev_plant::abi::*;
use hev_plant::model::{get_elem, set_elem};
use hev_plant::variables::{instantiation_token, variables, Causality, Slot, VarType, Variable};
use shm_schema::fields::FieldKind;
use shm_schema::{ControlCommand, PlantState};

/// The instance environment: where the logger callback puts this instance's messages.
type Log = Mutex<Vec<String>>;

unsafe extern "C" fn logger(env: *mut c_void, status: i32, cat: *const c_char, msg: *const c_char) {
    let log = unsafe { &*(env as *const Log) };
    let cat = unsafe { CStr::from_ptr(cat) }
        .to_string_lossy()
        .into_owned();
    let msg = unsafe { CStr::from_ptr(msg) }
        .to_string_lossy()
        .into_owned();
    log.lock().unwrap().push(format!("[{status} {cat}] {msg}"));
}

pub struct Fmu {
    pub inst: *mut c_void,
    pub vars: Vec<Variable>,
    log: Box<Log>,
}

impl Drop for Fmu {
    fn drop(&mut self) {
        unsafe { fmi3FreeInstance(self.inst) };
    }
}

impl Fmu {
    pub fn instantiate(name: &str) -> Self {
        let name = CString::new(name).unwrap();
        let token = CString::new(instantiation_token()).unwrap();
        let log: Box<Log> = Box::new(Mutex::new(Vec::new()));
        let env = &*log as *const Log as *mut c_void;
        let inst = unsafe {
            fmi3InstantiateCoSimulation(
                name.as_ptr(),
                token.as_ptr(),
                std::ptr::null(),
                false,
                false,
                false,
                false,
                std::ptr::null(),
                0,
                env,
                Some(logger),
                std::ptr::null(),
            )
        };
        assert!(!inst.is_null(), "instantiate failed");
        Self {
            inst,
            vars: variables(),
            log,
        }
    }

    /// The last message this instance logged.
    pub fn last_log(&self) -> String {
        self.log.lock().unwrap().last().cloned().unwrap_or_default()
    }

    pub fn vr(&self, name: &str) -> u32 {
        self.vars
            .iter()
            .find(|v| v.name == name)
            .unwrap_or_else(|| panic!("no variable {name}"))
            .vr
    }

    pub fn set_f64(&self, name: &str, x: f64) -> i32 {
        let vr = [self.vr(name)];
        unsafe { fmi3SetFloat64(self.inst, vr.as_ptr(), 1, [x].as_ptr(), 1) }
    }

    pub fn get_f64(&self, name: &str) -> f64 {
        let vr = [self.vr(name)];
        let mut x = [0.0];
        let s = unsafe { fmi3GetFloat64(self.inst, vr.as_ptr(), 1, x.as_mut_ptr(), 1) };
        assert_eq!(s, FMI3_OK, "get {name}: {}", self.last_log());
        x[0]
    }

    pub fn set_string(&self, name: &str, x: &str) -> i32 {
        let vr = [self.vr(name)];
        let c = CString::new(x).unwrap();
        unsafe { fmi3SetString(self.inst, vr.as_ptr(), 1, [c.as_ptr()].as_ptr(), 1) }
    }

    pub fn get_string(&self, name: &str) -> String {
        let vr = [self.vr(name)];
        let mut p = [std::ptr::null::<c_char>()];
        let s = unsafe { fmi3GetString(self.inst, vr.as_ptr(), 1, p.as_mut_ptr(), 1) };
        assert_eq!(s, FMI3_OK, "get {name}: {}", self.last_log());
        unsafe { CStr::from_ptr(p[0]) }
            .to_string_lossy()
            .into_owned()
    }

    pub fn enter_init(&self) -> i32 {
        unsafe { fmi3EnterInitializationMode(self.inst, false, 0.0, 0.0, false, 0.0) }
    }

    pub fn exit_init(&self) -> i32 {
        unsafe { fmi3ExitInitializationMode(self.inst) }
    }

    pub fn do_step(&self, t: f64, h: f64) -> (i32, bool) {
        let (mut ev, mut term, mut early, mut last) = (false, false, false, 0.0);
        let s = unsafe {
            fmi3DoStep(
                self.inst, t, h, true, &mut ev, &mut term, &mut early, &mut last,
            )
        };
        (s, term)
    }

    /// Every output of the PlantState, read through the typed getters (one call per type, as
    /// an importer batches them), assembled into the struct by the field tables.
    pub fn read_state(&self) -> PlantState {
        let mut st = PlantState::default();
        let outs: Vec<&Variable> = self
            .vars
            .iter()
            .filter(|v| v.causality == Causality::Output)
            .collect();
        for ty in [
            VarType::Float64,
            VarType::Int32,
            VarType::UInt32,
            VarType::UInt64,
        ] {
            let these: Vec<&&Variable> = outs
                .iter()
                .filter(|v| v.ty == ty && matches!(v.slot, Slot::State(..)))
                .collect();
            let vrs: Vec<u32> = these.iter().map(|v| v.vr).collect();
            let n = vrs.len();
            macro_rules! get {
                ($f:ident, $t:ty) => {{
                    let mut vals = vec![<$t>::default(); n];
                    let s = unsafe { $f(self.inst, vrs.as_ptr(), n, vals.as_mut_ptr(), n) };
                    assert_eq!(s, FMI3_OK, "{}: {}", stringify!($f), self.last_log());
                    for (v, x) in these.iter().zip(vals) {
                        if let Slot::State(f, i) = v.slot {
                            set_elem(&mut st, &f, i, x);
                        }
                    }
                }};
            }
            match ty {
                VarType::Float64 => get!(fmi3GetFloat64, f64),
                VarType::Int32 => get!(fmi3GetInt32, i32),
                VarType::UInt32 => get!(fmi3GetUInt32, u32),
                VarType::UInt64 => get!(fmi3GetUInt64, u64),
                VarType::String => {}
            }
        }
        st
    }

    /// Every input from a command, through the typed setters.
    pub fn write_command(&self, c: &ControlCommand) {
        for v in self.vars.iter().filter(|v| v.causality == Causality::Input) {
            let Slot::Command(f, i) = v.slot else {
                panic!("input {} is not a command field", v.name)
            };
            let vr = [v.vr];
            let s = unsafe {
                match f.kind {
                    FieldKind::F64 => fmi3SetFloat64(
                        self.inst,
                        vr.as_ptr(),
                        1,
                        [get_elem::<_, f64>(c, &f, i)].as_ptr(),
                        1,
                    ),
                    FieldKind::I32 => fmi3SetInt32(
                        self.inst,
                        vr.as_ptr(),
                        1,
                        [get_elem::<_, i32>(c, &f, i)].as_ptr(),
                        1,
                    ),
                    FieldKind::U32 => fmi3SetUInt32(
                        self.inst,
                        vr.as_ptr(),
                        1,
                        [get_elem::<_, u32>(c, &f, i)].as_ptr(),
                        1,
                    ),
                    FieldKind::U64 => fmi3SetUInt64(
                        self.inst,
                        vr.as_ptr(),
                        1,
                        [get_elem::<_, u64>(c, &f, i)].as_ptr(),
                        1,
                    ),
                }
            };
            assert_eq!(s, FMI3_OK, "set {}: {}", v.name, self.last_log());
        }
    }
}
