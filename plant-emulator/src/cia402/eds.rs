//! The drive's EDS (CiA 306 electronic data sheet), written from the
//! dictionary table: `plant-emulator/eds/epw-drive.eds` is this output (a
//! test holds it so), the file an integrator or python-canopen loads.

use super::dictionary::{Default, entries, record_name};
use std::fmt::Write;

/// The EDS text.
pub fn eds() -> String {
    let e = entries();
    let mut s = String::new();
    let _ = writeln!(s, "; The emulated CiA 402 drive of epw-plant (issue 25). Written by");
    let _ = writeln!(s, "; `cargo run -p epw-plant --example gen-eds`; do not edit by hand.");
    s.push_str(
        "\n[FileInfo]\nFileName=epw-drive.eds\nFileVersion=1\nFileRevision=0\nEDSVersion=4.0\n\
         Description=epw emulated CiA 402 drive (cyclic synchronous torque)\nCreatedBy=epw\n\n\
         [DeviceInfo]\nVendorName=epw\nVendorNumber=0x00000000\nProductName=epw emulated CiA 402 drive\n\
         ProductNumber=0x00000402\nRevisionNumber=0x00000001\nOrderCode=\nBaudRate_10=0\nBaudRate_20=0\nBaudRate_50=0\n\
         BaudRate_125=0\nBaudRate_250=0\nBaudRate_500=0\nBaudRate_800=0\nBaudRate_1000=1\nSimpleBootUpMaster=0\n\
         SimpleBootUpSlave=1\nGranularity=8\nDynamicChannelsSupported=0\nGroupMessaging=0\n",
    );
    let rx = e.iter().filter(|x| (0x1400..0x1600).contains(&x.index) && x.sub == 0).count();
    let tx = e.iter().filter(|x| (0x1800..0x1A00).contains(&x.index) && x.sub == 0).count();
    let _ = writeln!(
        s,
        "NrOfRXPDO={rx}\nNrOfTXPDO={tx}\nLSS_Supported=0\n\n[DummyUsage]\nDummy0001=0\nDummy0002=0\nDummy0003=0\nDummy0004=0\nDummy0005=0\nDummy0006=0\nDummy0007=0\n"
    );
    let mut indices: Vec<u16> = e.iter().map(|x| x.index).collect();
    indices.dedup();
    let mandatory = [0x1000u16, 0x1001, 0x1018];
    // CiA 306: the manufacturer-specific area (0x2000–0x5FFF) has its own list.
    let (m, rest): (Vec<u16>, Vec<u16>) = indices.iter().partition(|i| mandatory.contains(i));
    let (f, o): (Vec<u16>, Vec<u16>) = rest.iter().partition(|i| (0x2000..0x6000).contains(*i));
    for (section, list) in [("MandatoryObjects", &m), ("OptionalObjects", &o), ("ManufacturerObjects", &f)] {
        let _ = writeln!(s, "[{section}]\nSupportedObjects={}", list.len());
        for (k, i) in list.iter().enumerate() {
            let _ = writeln!(s, "{}=0x{i:04X}", k + 1);
        }
        s.push('\n');
    }
    for i in indices {
        let subs: Vec<_> = e.iter().filter(|x| x.index == i).collect();
        let record = subs.len() > 1 || subs[0].sub != 0 || record_name(i).is_some();
        if record {
            let name = record_name(i).unwrap_or(subs[0].name);
            let _ = writeln!(s, "[{i:04X}]\nParameterName={name}\nObjectType=0x9\nSubNumber={}\n", subs.len());
        }
        for x in subs {
            if record {
                let _ = writeln!(s, "[{i:04X}sub{:X}]", x.sub);
            } else {
                let _ = writeln!(s, "[{i:04X}]");
            }
            let default = match x.default {
                Default::Value(v) if x.data_type.signed() => {
                    format!("{}", can_proto::canopen::pdo::sign_extend(v, x.data_type.bytes() * 8))
                }
                Default::Value(v) => format!("0x{v:0w$X}", w = x.data_type.bytes() as usize * 2),
                Default::NodeId(b) => format!("$NODEID+0x{b:X}"),
            };
            let _ = writeln!(
                s,
                "ParameterName={}\nObjectType=0x7\nDataType=0x{:04X}\nAccessType={}\nDefaultValue={default}\nPDOMapping={}",
                x.name,
                x.data_type.code(),
                x.access.word(),
                u8::from(x.mappable)
            );
            if let Some((lo, hi)) = x.range {
                let _ = writeln!(s, "LowLimit={lo}\nHighLimit={hi}");
            }
            s.push('\n');
        }
    }
    s
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_shipped_eds_is_the_tables() {
        let shipped = include_str!("../../eds/epw-drive.eds");
        assert!(
            shipped == super::eds(),
            "plant-emulator/eds/epw-drive.eds is stale: cargo run -p epw-plant --example gen-eds > plant-emulator/eds/epw-drive.eds"
        );
    }
}
