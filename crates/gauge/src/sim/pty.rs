//! A pseudo-terminal pair for serving the simulated gauge where a serial device path is expected.

/// A pseudo-terminal pair for serving the simulator where a serial device path is expected.
///
/// The simulator serves the master side; a driver (or any serial program) opens `path`. The
/// slave side is kept open (by the [`PtyGuard`]) so that a client closing and reopening the path
/// does not end the session.
#[cfg(unix)]
pub struct Pty {
    master: serialport::TTYPort,
    /// The slave device path (`/dev/pts/N`).
    pub path: String,
    slave: serialport::TTYPort,
}

#[cfg(unix)]
impl Pty {
    /// Open a pty pair.
    pub fn open() -> std::io::Result<Pty> {
        use serialport::SerialPort;
        // The slave from `pair` holds no flock and no TIOCEXCL, so a client can open the path
        // (exclusively, as serialport does by default) while this process keeps it open.
        // `set_exclusive(false)` would take a shared flock and lock such clients out.
        let (master, slave) = serialport::TTYPort::pair().map_err(std::io::Error::from)?;
        let path = slave
            .name()
            .ok_or_else(|| std::io::Error::other("pty slave has no path"))?;
        Ok(Pty {
            master,
            path,
            slave,
        })
    }

    /// The master as an async stream for [`Simulator::serve`] (needs a tokio runtime), the
    /// path, and the guard that keeps the slave open.
    pub fn into_parts(self) -> std::io::Result<(tokio_serial::SerialStream, String, PtyGuard)> {
        let master =
            tokio_serial::SerialStream::try_from(self.master).map_err(std::io::Error::from)?;
        Ok((master, self.path, PtyGuard { _slave: self.slave }))
    }

    /// The master as a blocking port for [`Simulator::serve_blocking`], the path, and the guard.
    pub fn into_blocking(self) -> (serialport::TTYPort, String, PtyGuard) {
        (self.master, self.path, PtyGuard { _slave: self.slave })
    }
}

/// Keeps the slave side of a [`Pty`] open.
#[cfg(unix)]
pub struct PtyGuard {
    _slave: serialport::TTYPort,
}
