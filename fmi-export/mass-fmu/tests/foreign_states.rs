//! FMU states and instances the layer did not hand out, or has taken back, are refused with
//! fmi3Error / fmi2Error and leave the instance working: random addresses, zeroed and junk
//! memory, freed states, states of another instance or of a freed one, states whose contents
//! were changed behind the layer's back, and the same for instance pointers. Through the
//! exported C functions of both FMI versions, in this process: a crash fails the test.

use fmi_export::instance::Snapshot;
use fmi_export::types::*;
use mass::fmi2_exports::*;
use mass::fmi3_exports::*;
use mass::Mass;
use std::ffi::CString;

/// Deterministic pseudo-random addresses: small, aligned, unaligned and high ones.
fn addresses(seed: u64, n: usize) -> Vec<usize> {
    let mut x = seed;
    (0..n)
        .map(|k| {
            x = x.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            let r = (x >> 11) as usize;
            match k % 4 {
                0 => r % 4096 + 1,
                1 => r & !7,
                2 => r | 1,
                _ => r % (1 << 47),
            }
        })
        .collect()
}

/// Buffers the host might pass off as a state: zeroed and junk, 4 KiB each.
fn fake_states() -> Vec<Box<[u8; 4096]>> {
    let mut junk = Box::new([0u8; 4096]);
    for (k, b) in junk.iter_mut().enumerate() {
        *b = (k as u8).wrapping_mul(151).wrapping_add(7);
    }
    vec![Box::new([0u8; 4096]), junk]
}

/// What the FMI 3.0 instances logged, errors only.
static ERRORS: std::sync::Mutex<Vec<String>> = std::sync::Mutex::new(Vec::new());

unsafe extern "C" fn log3(_env: Fmi3InstanceEnvironment, status: Fmi3Status, _category: Fmi3String, message: Fmi3String) {
    // SAFETY: the layer's NUL-terminated message.
    let message = unsafe { std::ffi::CStr::from_ptr(message) }.to_string_lossy().into_owned();
    if status == Fmi3Status::Error {
        ERRORS.lock().unwrap_or_else(std::sync::PoisonError::into_inner).push(message);
    }
}

fn fmi3_instance(name: &str) -> Fmi3Instance {
    let name = CString::new(name).unwrap_or_default();
    let token = CString::new(fmi_export::description::instantiation_token::<Mass>()).unwrap_or_default();
    // SAFETY: valid NUL-terminated strings and no callbacks, as FMI 3.0 allows.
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
            std::ptr::null_mut(),
            Some(log3),
            std::ptr::null(),
        )
    };
    assert!(!inst.is_null());
    // SAFETY: a live instance.
    unsafe {
        assert_eq!(fmi3EnterInitializationMode(inst, false, 0.0, 0.0, false, 0.0), Fmi3Status::Ok);
        assert_eq!(fmi3ExitInitializationMode(inst), Fmi3Status::Ok);
    }
    inst
}

/// One step of 0.01 s from `*t`; `*t` moves on when it was taken.
fn fmi3_steps(inst: Fmi3Instance, t: &mut f64) -> Fmi3Status {
    let (mut a, mut b, mut c, mut last) = (false, false, false, 0.0);
    // SAFETY: valid out-parameters; the instance may be anything (that is the test).
    let status = unsafe { fmi3DoStep(inst, *t, 0.01, true, &mut a, &mut b, &mut c, &mut last) };
    if status == Fmi3Status::Ok {
        *t += 0.01;
    }
    status
}

fn fmi2_steps(c: Fmi2Component, t: &mut f64) -> Fmi2Status {
    // SAFETY: the instance may be anything (that is the test).
    let status = unsafe { fmi2DoStep(c, *t, 0.01, 1) };
    if status == Fmi3Status::Ok {
        *t += 0.01;
    }
    status
}

fn fmi3_get(inst: Fmi3Instance) -> Fmi3FmuState {
    let mut state: Fmi3FmuState = std::ptr::null_mut();
    // SAFETY: a live instance and a NULL slot.
    assert_eq!(unsafe { fmi3GetFMUState(inst, &mut state) }, Fmi3Status::Ok);
    state
}

/// Every call that takes `state` refuses it, and the instance still steps.
fn fmi3_refuses(inst: Fmi3Instance, state: Fmi3FmuState, t: &mut f64) {
    let mut size = 0usize;
    let mut slot = state;
    // SAFETY: valid out-parameters; `state` is the pointer under test.
    unsafe {
        assert_eq!(fmi3SetFMUState(inst, state), Fmi3Status::Error, "fmi3SetFMUState({state:?})");
        assert_eq!(fmi3SerializedFMUStateSize(inst, state, &mut size), Fmi3Status::Error);
        assert_eq!(fmi3GetFMUState(inst, &mut slot), Fmi3Status::Error, "fmi3GetFMUState into {state:?}");
        assert_eq!(slot, state, "a refused slot is left as it was");
        assert_eq!(fmi3FreeFMUState(inst, &mut slot), Fmi3Status::Error, "fmi3FreeFMUState({state:?})");
        assert_eq!(slot, state);
    }
    assert_eq!(fmi3_steps(inst, t), Fmi3Status::Ok, "the instance still steps");
}

#[test]
fn fmi3_refuses_every_state_it_did_not_make_and_keeps_working() {
    let inst = fmi3_instance("a");
    let other = fmi3_instance("b");
    let mut t = 0.0;
    for address in addresses(1, 400) {
        fmi3_refuses(inst, address as Fmi3FmuState, &mut t);
    }
    for mut fake in fake_states() {
        fmi3_refuses(inst, fake.as_mut_ptr() as Fmi3FmuState, &mut t);
    }
    // An instance is not a state, nor a state an instance.
    fmi3_refuses(inst, other, &mut t);
    // Another instance's state.
    let theirs = fmi3_get(other);
    fmi3_refuses(inst, theirs, &mut t);
    // A state whose contents changed behind the layer's back.
    let mut ours = fmi3_get(inst);
    // SAFETY: `ours` is a live Snapshot<Mass> this layer boxed; the test scribbles on it as a
    // buggy host would.
    unsafe { (*(ours as *mut Snapshot<Mass>)).time += 1.0 };
    let mut size = 0usize;
    // SAFETY: the state back as it was: accepted again, then freed (once; twice is refused).
    unsafe {
        assert_eq!(fmi3SetFMUState(inst, ours), Fmi3Status::Error, "a changed state is not loaded");
        assert_eq!(fmi3SerializedFMUStateSize(inst, ours, &mut size), Fmi3Status::Error);
        (*(ours as *mut Snapshot<Mass>)).time -= 1.0;
        assert_eq!(fmi3SetFMUState(inst, ours), Fmi3Status::Ok);
        let freed = ours;
        assert_eq!(fmi3FreeFMUState(inst, &mut ours), Fmi3Status::Ok);
        assert!(ours.is_null());
        fmi3_refuses(inst, freed, &mut t);
    }
    // States of a freed instance went with it; so did the instance.
    let other_state = theirs;
    // SAFETY: `other` is live until here; afterwards it and its state are the pointers under test.
    unsafe { fmi3FreeInstance(other) };
    fmi3_refuses(inst, other_state, &mut t);
    assert_eq!(fmi3_steps(other, &mut t), Fmi3Status::Error, "a freed instance is refused");
    for address in addresses(2, 200) {
        assert_eq!(fmi3_steps(address as Fmi3Instance, &mut t), Fmi3Status::Error);
        // SAFETY: a void function on the pointer under test: refused, nothing freed.
        unsafe { fmi3FreeInstance(address as Fmi3Instance) };
    }
    // SAFETY: freeing a freed instance again frees nothing.
    unsafe { fmi3FreeInstance(other) };
    assert_eq!(fmi3_steps(inst, &mut t), Fmi3Status::Ok);
    // SAFETY: the live instance, freed once.
    unsafe { fmi3FreeInstance(inst) };
    let errors = ERRORS.lock().unwrap_or_else(std::sync::PoisonError::into_inner).join("\n");
    for said in [
        "a: fmi3SetFMUState: FMU state 0x",
        "was not made by this FMU, or was already freed",
        "belongs to another instance",
        "was changed since this FMU stored it (checksum differs)",
        "a: fmi3GetFMUState: FMU state",
        "a: fmi3FreeFMUState: FMU state",
        "is an instance, not an FMU state",
    ] {
        assert!(errors.contains(said), "the log never says {said:?}");
    }
}

fn fmi2_instance(name: &str) -> Fmi2Component {
    let name = CString::new(name).unwrap_or_default();
    let guid = CString::new(fmi_export::description::instantiation_token::<Mass>()).unwrap_or_default();
    let callbacks = Fmi2CallbackFunctions {
        logger: None,
        allocate_memory: std::ptr::null(),
        free_memory: std::ptr::null(),
        step_finished: std::ptr::null(),
        component_environment: std::ptr::null_mut(),
    };
    // SAFETY: valid strings and callback table.
    let c = unsafe { fmi2Instantiate(name.as_ptr(), FMI2_CO_SIMULATION, guid.as_ptr(), std::ptr::null(), &callbacks, 0, 0) };
    assert!(!c.is_null());
    // SAFETY: a live instance.
    unsafe {
        assert_eq!(fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), Fmi3Status::Ok);
        assert_eq!(fmi2EnterInitializationMode(c), Fmi3Status::Ok);
        assert_eq!(fmi2ExitInitializationMode(c), Fmi3Status::Ok);
    }
    c
}

fn fmi2_refuses(c: Fmi2Component, state: Fmi2FmuState, t: &mut f64) {
    let mut size = 0usize;
    let mut slot = state;
    // SAFETY: valid out-parameters; `state` is the pointer under test.
    unsafe {
        assert_eq!(fmi2SetFMUstate(c, state), Fmi3Status::Error, "fmi2SetFMUstate({state:?})");
        assert_eq!(fmi2SerializedFMUstateSize(c, state, &mut size), Fmi3Status::Error);
        assert_eq!(fmi2GetFMUstate(c, &mut slot), Fmi3Status::Error);
        assert_eq!(slot, state);
        assert_eq!(fmi2FreeFMUstate(c, &mut slot), Fmi3Status::Error);
        assert_eq!(slot, state);
    }
    assert_eq!(fmi2_steps(c, t), Fmi3Status::Ok, "the instance still steps");
}

#[test]
fn fmi2_refuses_every_state_it_did_not_make_and_keeps_working() {
    let c = fmi2_instance("a");
    let other = fmi2_instance("b");
    let mut t = 0.0;
    for address in addresses(3, 400) {
        fmi2_refuses(c, address as Fmi2FmuState, &mut t);
    }
    for mut fake in fake_states() {
        fmi2_refuses(c, fake.as_mut_ptr() as Fmi2FmuState, &mut t);
    }
    let mut theirs: Fmi2FmuState = std::ptr::null_mut();
    let mut ours: Fmi2FmuState = std::ptr::null_mut();
    // SAFETY: live instances, NULL slots; then the pointers under test.
    unsafe {
        assert_eq!(fmi2GetFMUstate(other, &mut theirs), Fmi3Status::Ok);
        fmi2_refuses(c, theirs, &mut t);
        assert_eq!(fmi2GetFMUstate(c, &mut ours), Fmi3Status::Ok);
        // Zeroed mass, as the host's junk once gave: not loaded (the state is ours to free).
        (*(ours as *mut Snapshot<Mass>)).model.mass = 0.0;
        assert_eq!(fmi2SetFMUstate(c, ours), Fmi3Status::Error, "a changed state is not loaded");
        let freed = ours;
        assert_eq!(fmi2FreeFMUstate(c, &mut ours), Fmi3Status::Ok);
        fmi2_refuses(c, freed, &mut t);
        fmi2FreeInstance(other);
        fmi2_refuses(c, theirs, &mut t);
        assert_eq!(fmi2_steps(other, &mut t), Fmi3Status::Error);
        for address in addresses(4, 200) {
            assert_eq!(fmi2_steps(address as Fmi2Component, &mut t), Fmi3Status::Error);
            fmi2FreeInstance(address as Fmi2Component);
        }
        fmi2FreeInstance(c);
    }
}
