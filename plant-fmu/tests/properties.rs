//! FMU-state deserialization meets arbitrary bytes and damaged real states: refused with an
//! error, or accepted only when the state passes every check a set makes. Never a panic.
// Test helpers: a failed unwrap here is a failed test.
#![allow(clippy::unwrap_used)]

use fmi_export::instance::{Instance, Interface};
use proptest::prelude::*;
use quadrotor::model::Quadrotor;

fn instance(interface: Interface) -> Instance<Quadrotor> {
    Instance::new("prop".into(), interface, false, fmi_export::instance::LogCallback::Fmi3(None), std::ptr::null_mut())
}

fn a_valid_state() -> Vec<u8> {
    let mut inst = instance(Interface::CoSimulation);
    inst.enter_initialization(0.0, None).unwrap();
    inst.exit_initialization().unwrap();
    inst.do_step(0.0, 0.01).unwrap();
    inst.serialize(&inst.snapshot().unwrap())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..1000)) {
        for interface in [Interface::CoSimulation, Interface::ModelExchange] {
            let _ = instance(interface).deserialize(&bytes);
        }
    }

    #[test]
    fn a_damaged_state_is_refused_or_valid(at in 0usize..1000, value in any::<u8>(), len in 0usize..1000) {
        let mut bytes = a_valid_state();
        let at = at % bytes.len();
        bytes[at] = value;
        bytes.truncate(len.max(1).min(bytes.len()));
        if let Ok(snapshot) = instance(Interface::CoSimulation).deserialize(&bytes) {
            prop_assert!(snapshot.model.check().is_ok());
            prop_assert!(snapshot.time.is_finite());
        }
    }
}
