//! The pointers this layer has handed to the host and not yet taken back: every live instance
//! and FMU state, with the model type that made it, and for a state the instance it belongs to
//! and a checksum of its contents. Every pointer the host passes in is looked up here before it
//! is dereferenced, so a foreign, freed, mistyped or scribbled-over pointer is refused with a
//! message instead of being read (the FMI standards leave such a call undefined; a host crash
//! there takes a whole simulation tool down with it).
//!
//! A state belongs to the instance that made it (fmi3GetFMUState / fmi3DeserializeFMUState of
//! that instance): another instance refuses it, and freeing an instance frees its states, as
//! fmi3FreeInstance's "frees all the allocated memory" asks.

use crate::model::Model;
use std::any::TypeId;
use std::collections::BTreeMap;
use std::sync::{Mutex, MutexGuard, PoisonError};

#[derive(Clone, Copy, Debug)]
enum Entry {
    Instance { model: TypeId },
    State { model: TypeId, owner: usize, checksum: u64 },
}

/// Address -> what lives there. A BTreeMap because it can be built in a `static`.
static LIVE: Mutex<BTreeMap<usize, Entry>> = Mutex::new(BTreeMap::new());

fn live() -> MutexGuard<'static, BTreeMap<usize, Entry>> {
    // Every change under the lock is one insert or remove: a panic elsewhere cannot leave the
    // map half changed, so a poisoned lock is still a sound map.
    LIVE.lock().unwrap_or_else(PoisonError::into_inner)
}

/// FNV-1a over a state's serialized bytes: cheap, and any change to the contents changes it.
pub(crate) fn checksum(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |hash, &b| (hash ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

pub(crate) fn add_instance<M: Model>(instance: usize) {
    live().insert(instance, Entry::Instance { model: TypeId::of::<M>() });
}

/// Ok when `instance` is a live instance of model `M`.
pub(crate) fn check_instance<M: Model>(instance: usize) -> Result<(), String> {
    instance_in::<M>(&live(), instance)
}

fn instance_in<M: Model>(live: &BTreeMap<usize, Entry>, instance: usize) -> Result<(), String> {
    match live.get(&instance) {
        Some(Entry::Instance { model }) if *model == TypeId::of::<M>() => Ok(()),
        Some(Entry::Instance { .. }) => Err(format!("instance {instance:#x} is an instance of another model")),
        Some(Entry::State { .. }) => Err(format!("instance {instance:#x} is an FMU state, not an instance")),
        None => Err(format!("instance {instance:#x} is not a live instance of this FMU (never made by it, or already freed)")),
    }
}

/// Forgets `instance`; the addresses of its states, forgotten too, are the caller's to free.
pub(crate) fn remove_instance<M: Model>(instance: usize) -> Result<Vec<usize>, String> {
    let mut live = live();
    instance_in::<M>(&live, instance)?;
    live.remove(&instance);
    let states: Vec<usize> = live.iter().filter(|(_, e)| matches!(e, Entry::State { owner, .. } if *owner == instance)).map(|(&a, _)| a).collect();
    for state in &states {
        live.remove(state);
    }
    Ok(states)
}

pub(crate) fn add_state<M: Model>(state: usize, owner: usize, checksum: u64) {
    live().insert(state, Entry::State { model: TypeId::of::<M>(), owner, checksum });
}

/// The checksum `state` had when it was last stored, when it is a live state of instance `owner`.
pub(crate) fn check_state<M: Model>(state: usize, owner: usize) -> Result<u64, String> {
    state_in::<M>(&live(), state, owner)
}

fn state_in<M: Model>(live: &BTreeMap<usize, Entry>, state: usize, owner: usize) -> Result<u64, String> {
    match live.get(&state) {
        Some(&Entry::State { model, owner: o, checksum }) if model == TypeId::of::<M>() && o == owner => Ok(checksum),
        Some(Entry::State { model, .. }) if *model == TypeId::of::<M>() => Err(format!("FMU state {state:#x} belongs to another instance")),
        Some(Entry::State { .. }) => Err(format!("FMU state {state:#x} is a state of another model")),
        Some(Entry::Instance { .. }) => Err(format!("FMU state {state:#x} is an instance, not an FMU state")),
        None => Err(format!("FMU state {state:#x} was not made by this FMU, or was already freed")),
    }
}

/// Records the new contents' checksum of a state overwritten in place.
pub(crate) fn restamp_state(state: usize, checksum: u64) {
    if let Some(Entry::State { checksum: c, .. }) = live().get_mut(&state) {
        *c = checksum;
    }
}

/// Forgets a live state of `owner` (checked as [`check_state`]); the caller frees it.
pub(crate) fn remove_state<M: Model>(state: usize, owner: usize) -> Result<(), String> {
    let mut live = live();
    state_in::<M>(&live, state, owner)?;
    live.remove(&state);
    Ok(())
}
