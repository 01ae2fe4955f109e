//! How a `bvip` command ended, as its exit status: one status per kind of ending, so that a script (a CI
//! job, a batch of runs) can tell a walk that failed from a tool that could not run.
//!
//! An error carries its kind as an [`Exit`] anywhere in its chain (`anyhow`'s context or source);
//! [`Exit::of`] finds it. Usage errors are clap's own, with the same status.

/// The kinds of ending and their exit statuses (`bvip --help` lists them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum Exit {
    /// An error of no other kind (a file that cannot be written, a bus that fails mid-run): 1.
    #[error("error")]
    Failed,
    /// The command line is wrong (unknown flag, missing or malformed argument): 2, as clap exits.
    #[error("usage error")]
    Usage,
    /// The configuration is wrong: the file, an environment variable or a flag's value (a map that does
    /// not load, a start inside a wall, a setting out of range): 3.
    #[error("configuration error")]
    Config,
    /// A service (or the router) failed: it exited, did not come up in time, or cannot be reached: 4.
    #[error("a service failed")]
    ServiceFailed,
    /// The command ran and its check failed: the person did not reach the goal (`up`, `guide`), a
    /// benchmark length differed (`plan scen`), a service is not alive (`alive`): 5.
    #[error("check failed")]
    CheckFailed,
    /// Stopped by Ctrl-C or SIGTERM; `up` and `guide` still print the summary so far: 130.
    #[error("interrupted")]
    Interrupted,
}

impl Exit {
    /// The exit status.
    pub fn code(self) -> u8 {
        match self {
            Exit::Failed => 1,
            Exit::Usage => 2,
            Exit::Config => 3,
            Exit::ServiceFailed => 4,
            Exit::CheckFailed => 5,
            Exit::Interrupted => 130,
        }
    }

    /// The kind `error` carries, [`Exit::Failed`] when none.
    pub fn of(error: &anyhow::Error) -> Exit {
        error
            .downcast_ref::<Exit>()
            .copied()
            .unwrap_or(Exit::Failed)
    }

    /// An error of this kind with `message` on top.
    pub fn error(self, message: impl std::fmt::Display + Send + Sync + 'static) -> anyhow::Error {
        anyhow::Error::new(self).context(message)
    }
}

/// The exit statuses as `--help` prints them.
pub const HELP: &str = "Exit status: 0 done (the goal reached); 1 an error of no other kind; 2 usage \
error; 3 configuration error (file, environment or a flag's value); 4 a service failed (exited, not up \
in time, unreachable); 5 a check failed (the goal not reached, a benchmark mismatch, a service not \
alive); 130 interrupted (Ctrl-C or SIGTERM).";

#[cfg(test)]
mod tests {
    use super::*;
    use anyhow::Context;

    #[test]
    fn the_kind_is_found_under_any_context_and_defaults_to_failed() {
        let e: anyhow::Result<()> = Err(std::io::Error::other("disk full")).context("cannot write");
        assert_eq!(Exit::of(&e.unwrap_err()), Exit::Failed);
        let e = Exit::ServiceFailed
            .error("mpc exited")
            .context("while guiding");
        assert_eq!(Exit::of(&e), Exit::ServiceFailed);
        assert_eq!(
            format!("{e:#}"),
            "while guiding: mpc exited: a service failed"
        );
        let e: anyhow::Result<()> = Err(std::io::Error::other("no such file"))
            .context(Exit::Config)
            .context("the map");
        assert_eq!(Exit::of(&e.unwrap_err()), Exit::Config);
        let codes: Vec<u8> = [
            Exit::Failed,
            Exit::Usage,
            Exit::Config,
            Exit::ServiceFailed,
            Exit::CheckFailed,
            Exit::Interrupted,
        ]
        .map(Exit::code)
        .to_vec();
        assert_eq!(codes, [1, 2, 3, 4, 5, 130]);
    }
}
