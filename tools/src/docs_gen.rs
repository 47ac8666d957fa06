//! Man pages and shell completions for `epwd`, `epw` and `epw-plant`,
//! rendered from the clap definitions the binaries parse ([`epwd::args`],
//! [`crate::args`]), so they cannot drift from the flags: `epw manpages
//! --out DIR` (one page per command and one per subcommand, `epwd-status.1`
//! …, as git's are), `epw completions SHELL --bin NAME`. The Debian package
//! ships both (`cargo xtask deb`).

use anyhow::{Context, Result};
use clap::CommandFactory;
use std::path::{Path, PathBuf};

/// The three binaries' command definitions, by name.
pub fn commands() -> Vec<clap::Command> {
    vec![epwd::args::Cli::command(), crate::args::Cli::command(), crate::args::plant::Cli::command()]
}

/// The command of binary `bin`.
pub fn command(bin: &str) -> Option<clap::Command> {
    commands().into_iter().find(|c| c.get_name() == bin)
}

/// Writes `<bin>.1` and `<bin>-<sub>.1` for every binary and visible
/// subcommand into `dir`; returns the files.
pub fn write_manpages(dir: &Path) -> Result<Vec<PathBuf>> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let mut files = Vec::new();
    for cmd in commands() {
        let cmd = cmd.version(epwd::provenance::VERSION);
        let name = cmd.get_name().to_string();
        files.push(render(&cmd.clone(), &name, dir)?);
        for sub in cmd.get_subcommands().filter(|s| !s.is_hide_set()) {
            let page = format!("{name}-{}", sub.get_name());
            let sub =
                sub.clone().display_name(page.clone()).bin_name(format!("{name} {}", sub.get_name())).version(epwd::provenance::VERSION);
            files.push(render(&sub, &page, dir)?);
        }
    }
    Ok(files)
}

fn render(cmd: &clap::Command, page: &str, dir: &Path) -> Result<PathBuf> {
    let mut buf = Vec::new();
    clap_mangen::Man::new(cmd.clone())
        .title(page.to_uppercase())
        .section("1")
        .source(format!("epw {}", epwd::provenance::VERSION))
        .manual("epw")
        .render(&mut buf)?;
    let p = dir.join(format!("{page}.1"));
    std::fs::write(&p, buf).with_context(|| format!("cannot write {}", p.display()))?;
    Ok(p)
}

/// The completion script of `bin` for `shell`.
pub fn completions(shell: clap_complete::Shell, bin: &str) -> Result<Vec<u8>> {
    let mut cmd = command(bin).with_context(|| format!("no binary {bin:?}: epwd, epw or epw-plant"))?;
    let mut buf = Vec::new();
    clap_complete::generate(shell, &mut cmd, bin, &mut buf);
    Ok(buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_binary_and_subcommand_has_a_page_and_completions_name_the_flags() {
        let dir = std::env::temp_dir().join(format!("epw-man-{}", std::process::id()));
        let files = write_manpages(&dir).unwrap();
        let names: Vec<String> = files.iter().map(|p| p.file_name().unwrap().to_string_lossy().into_owned()).collect();
        for want in ["epwd.1", "epwd-status.1", "epwd-faults.1", "epwd-run.1", "epw.1", "epw-simulate.1", "epw-plant.1", "epw-plant-run.1"]
        {
            assert!(names.iter().any(|n| n == want), "{want} not in {names:?}");
        }
        let status = std::fs::read_to_string(dir.join("epwd-status.1")).unwrap();
        assert!(status.contains(".TH EPWD-STATUS 1") && status.contains("prometheus"), "{status}");
        std::fs::remove_dir_all(&dir).unwrap();
        let bash = String::from_utf8(completions(clap_complete::Shell::Bash, "epwd").unwrap()).unwrap();
        assert!(bash.contains("--format") && bash.contains("check-config"), "{bash}");
        assert!(completions(clap_complete::Shell::Zsh, "nothing").is_err());
    }
}
