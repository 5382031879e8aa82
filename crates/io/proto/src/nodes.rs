//! Process (node) names: one node per process and instance.

/// The plant's node.
pub const PLANT: &str = "torqueloop-plant";
/// A controller's node: `torqueloop-controller/source-<id>` (see [`controller`]); match it
/// with [`crate::ipc::node_alive`], which takes the `/…` suffix.
pub const CONTROLLER: &str = "torqueloop-controller";

/// The node name of the controller with command source `source_id`: one live controller per
/// source id and instance.
pub fn controller(source_id: u32) -> String {
    format!("{CONTROLLER}/source-{source_id}")
}
/// The supervisor's node.
pub const SUPERVISOR: &str = "torqueloop-supervisor";
