//! The plugins linked into the engine. They are created through the same construction traits
//! and configuration parser as dynamic plugins, so a configuration means the same either way.

use servoscore_dynamixel::Dynamixel;
use servoscore_otamatone::Otamatone;
use servoscore_plugin_sdk::abi::ABI_VERSION;
use servoscore_plugin_sdk::guest::{
    self, HardwarePlugin, InstrumentPlugin, SDK_VERSION, TunerPlugin,
};
use servoscore_plugin_sdk::{Hardware, Instrument, Tuner};
use servoscore_sim::Sim;
use servoscore_tuner_default::FactoryGains;
use servoscore_tuner_pmm::Pmm;

use super::{PluginError, PluginKind, PluginMeta, PluginSource};

fn meta(kind: PluginKind, name: &str, version: &str) -> PluginMeta {
    PluginMeta {
        kind,
        name: name.to_string(),
        version: version.to_string(),
        sdk_version: SDK_VERSION.to_string(),
        abi_version: ABI_VERSION,
        origin: "built-in".to_string(),
    }
}

/// Every built-in plugin.
pub fn builtin_plugins() -> Vec<PluginMeta> {
    vec![
        meta(PluginKind::Instrument, Otamatone::NAME, Otamatone::VERSION),
        meta(PluginKind::Tuner, FactoryGains::NAME, FactoryGains::VERSION),
        meta(PluginKind::Tuner, Pmm::NAME, Pmm::VERSION),
        meta(PluginKind::Hardware, Sim::NAME, Sim::VERSION),
        meta(PluginKind::Hardware, Dynamixel::NAME, Dynamixel::VERSION),
        #[cfg(feature = "ros2")]
        meta(
            PluginKind::Hardware,
            <servoscore_ros2::Ros2 as HardwarePlugin>::NAME,
            <servoscore_ros2::Ros2 as HardwarePlugin>::VERSION,
        ),
    ]
}

/// The configuration keys built-in plugin `name` of `kind` declares.
pub(super) fn config_schema(
    kind: PluginKind,
    name: &str,
) -> Option<Vec<servoscore_plugin_sdk::ConfigKey>> {
    match (kind, name) {
        (PluginKind::Instrument, Otamatone::NAME) => Otamatone::config_schema(),
        (PluginKind::Tuner, FactoryGains::NAME) => FactoryGains::config_schema(),
        (PluginKind::Tuner, Pmm::NAME) => Pmm::config_schema(),
        (PluginKind::Hardware, Sim::NAME) => Sim::config_schema(),
        (PluginKind::Hardware, Dynamixel::NAME) => Dynamixel::config_schema(),
        #[cfg(feature = "ros2")]
        (PluginKind::Hardware, "ros2") => {
            <servoscore_ros2::Ros2 as HardwarePlugin>::config_schema()
        }
        _ => None,
    }
}

/// Whether a built-in plugin of `kind` is called `name` in this build, or in a build with
/// more features (`ros2`): a rig's `plugin = "<name>"` then means the built-in, never a library
/// of that name on the search path.
pub(super) fn is_builtin(kind: PluginKind, name: &str) -> bool {
    builtin_plugins()
        .iter()
        .any(|m| m.kind == kind && m.name == name)
        || (kind == PluginKind::Hardware && name == "ros2")
}

pub(super) fn available(kind: PluginKind) -> String {
    let names: Vec<String> = builtin_plugins()
        .into_iter()
        .filter(|m| m.kind == kind)
        .map(|m| m.name)
        .collect();
    if names.is_empty() {
        "none yet".to_string()
    } else {
        names.join(", ")
    }
}

fn create_error(name: &str, message: String) -> PluginError {
    PluginError::Create {
        plugin: PluginSource::Builtin(name.to_string()),
        message,
    }
}

pub(super) fn instrument(name: &str, config: &str) -> Result<Box<dyn Instrument>, PluginError> {
    match name {
        Otamatone::NAME => {
            let config = guest::parse_config(config).map_err(|e| create_error(name, e.0))?;
            Ok(Box::new(
                <Otamatone as InstrumentPlugin>::new(config)
                    .map_err(|e| create_error(name, e.0))?,
            ))
        }
        _ => Err(PluginError::UnknownBuiltin {
            kind: PluginKind::Instrument,
            name: name.to_string(),
            available: available(PluginKind::Instrument),
        }),
    }
}

pub(super) fn tuner(name: &str, config: &str) -> Result<Box<dyn Tuner>, PluginError> {
    match name {
        FactoryGains::NAME => {
            let config = guest::parse_config(config).map_err(|e| create_error(name, e.0))?;
            Ok(Box::new(
                <FactoryGains as TunerPlugin>::new(config).map_err(|e| create_error(name, e.0))?,
            ))
        }
        Pmm::NAME => {
            let config = guest::parse_config(config).map_err(|e| create_error(name, e.0))?;
            Ok(Box::new(
                <Pmm as TunerPlugin>::new(config).map_err(|e| create_error(name, e.0))?,
            ))
        }
        _ => Err(PluginError::UnknownBuiltin {
            kind: PluginKind::Tuner,
            name: name.to_string(),
            available: available(PluginKind::Tuner),
        }),
    }
}

pub(super) fn hardware(name: &str, config: &str) -> Result<Box<dyn Hardware>, PluginError> {
    match name {
        Sim::NAME => {
            let config = guest::parse_config(config).map_err(|e| create_error(name, e.0))?;
            Ok(Box::new(
                <Sim as HardwarePlugin>::new(config).map_err(|e| create_error(name, e.0))?,
            ))
        }
        Dynamixel::NAME => {
            let config = guest::parse_config(config).map_err(|e| create_error(name, e.0))?;
            Ok(Box::new(
                <Dynamixel as HardwarePlugin>::new(config).map_err(|e| create_error(name, e.0))?,
            ))
        }
        #[cfg(feature = "ros2")]
        servoscore_ros2::Ros2::NAME => {
            let config = guest::parse_config(config).map_err(|e| create_error(name, e.0))?;
            Ok(Box::new(
                <servoscore_ros2::Ros2 as HardwarePlugin>::new(config)
                    .map_err(|e| create_error(name, e.0))?,
            ))
        }
        #[cfg(not(feature = "ros2"))]
        "ros2" => Err(create_error(
            name,
            "this servoscore was built without ROS 2: build it with `cargo build --release --features ros2` (docs/ros2.md)".into(),
        )),
        _ => Err(PluginError::UnknownBuiltin {
            kind: PluginKind::Hardware,
            name: name.to_string(),
            available: available(PluginKind::Hardware),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pmm_tuner_is_built_in() {
        assert!(
            builtin_plugins()
                .iter()
                .any(|m| m.kind == PluginKind::Tuner && m.name == "pmm")
        );
        let pmm = tuner("pmm", "structure = \"pid\"\nform = \"itae\"\nwm = \"auto\"").unwrap();
        assert_eq!(pmm.describe().name, "pmm");
        assert!(
            pmm.describe()
                .description
                .contains("partial model matching")
        );
        let Err(err) = tuner("pmm", "form = \"chebyshev\"") else {
            panic!("an unknown form is refused")
        };
        assert!(err.to_string().contains("chebyshev"), "{err}");
    }

    /// The `dynamixel` plugin is built in, describes the rig's joints without opening
    /// anything (a real robot: `simulated` is false), and refuses a bad table by its key.
    #[test]
    fn the_dynamixel_plugin_is_built_in() {
        let rig = crate::rig::Rig::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../rigs/sciurus17-dynamixel.toml"
        )))
        .unwrap();
        let config = &rig.hardware.as_ref().unwrap().config_toml;
        let info = hardware("dynamixel", config).unwrap().describe();
        assert_eq!(info.name, "dynamixel");
        assert!(!info.simulated);
        assert!(info.supports_effort && info.has_audio);
        assert_eq!(info.joints.len(), 7);
        assert_eq!(info.joints[3].name, "l_arm_joint4");
        assert_eq!(info.joints[3].min_position, -2.726204);
        assert!((info.joints[0].resolution_rad - std::f64::consts::TAU / 4096.0).abs() < 1e-15);
        let Err(err) = hardware("dynamixel", "port = \"/dev/null\"\nbaud = 12\njoints = []") else {
            panic!("a bad baud rate is refused")
        };
        assert!(err.to_string().contains("baud = 12"), "{err}");
    }
}
