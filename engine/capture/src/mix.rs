//! Interleaved frames → one mono stream: the mixdown of all channels, or one channel picked.

/// Which part of a multi-channel input becomes the mono signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ChannelPick {
    /// The mean of all channels of each frame.
    #[default]
    Mix,
    /// One channel, counted from 0.
    Channel(u16),
}

impl ChannelPick {
    /// `None` → [`ChannelPick::Mix`], `Some(c)` → channel `c`.
    pub fn from_option(channel: Option<u16>) -> ChannelPick {
        channel.map_or(ChannelPick::Mix, ChannelPick::Channel)
    }

    /// Checks the pick against a device's channel count.
    pub fn check(self, channels: u16) -> Result<(), String> {
        match self {
            ChannelPick::Channel(c) if c >= channels => Err(format!(
                "channel {c} does not exist: the input has {channels} channel(s), numbered 0 to {}",
                channels.saturating_sub(1)
            )),
            _ if channels == 0 => Err("the input has no channels".to_string()),
            _ => Ok(()),
        }
    }

    /// The mono sample of one frame (`frame.len()` = the channel count). A channel beyond the
    /// frame reads as silence (the pick is checked when the stream opens).
    #[inline]
    pub fn mono<T: Copy>(self, frame: &[T], to_f32: impl Fn(T) -> f32) -> f32 {
        match self {
            ChannelPick::Mix => {
                if frame.is_empty() {
                    return 0.0;
                }
                let sum: f32 = frame.iter().map(|&x| to_f32(x)).sum();
                sum / frame.len() as f32
            }
            ChannelPick::Channel(c) => frame.get(usize::from(c)).map_or(0.0, |&x| to_f32(x)),
        }
    }

    /// The mono samples of interleaved `data` with `channels` channels, one per whole frame
    /// (a trailing incomplete frame is ignored). No allocation: an iterator.
    pub fn frames<'a, T: Copy + 'a>(
        self,
        data: &'a [T],
        channels: u16,
        to_f32: impl Fn(T) -> f32 + Copy + 'a,
    ) -> impl Iterator<Item = f32> + 'a {
        data.chunks_exact(usize::from(channels.max(1)))
            .map(move |frame| self.mono(frame, to_f32))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixdown_averages_each_frame() {
        let data = [1.0f32, 0.0, 0.5, 0.5, -1.0, 1.0, 0.25];
        let mono: Vec<f32> = ChannelPick::Mix.frames(&data, 2, |x| x).collect();
        assert_eq!(mono, vec![0.5, 0.5, 0.0]);
    }

    #[test]
    fn a_picked_channel_is_taken_as_it_is() {
        let data = [1i16, 2, 3, 4, 5, 6];
        let mono: Vec<f32> = ChannelPick::Channel(2)
            .frames(&data, 3, f32::from)
            .collect();
        assert_eq!(mono, vec![3.0, 6.0]);
        let first: Vec<f32> = ChannelPick::Channel(0)
            .frames(&data, 3, f32::from)
            .collect();
        assert_eq!(first, vec![1.0, 4.0]);
    }

    #[test]
    fn a_channel_beyond_the_device_is_refused_by_name() {
        let e = ChannelPick::Channel(2).check(2).unwrap_err();
        assert!(
            e.contains("channel 2 does not exist") && e.contains("0 to 1"),
            "{e}"
        );
        assert!(ChannelPick::Channel(1).check(2).is_ok());
        assert!(ChannelPick::Mix.check(1).is_ok());
        assert!(ChannelPick::Mix.check(0).is_err());
    }

    #[test]
    fn mono_input_is_unchanged_by_the_mixdown() {
        let data = [0.1f32, -0.2, 0.3];
        let mono: Vec<f32> = ChannelPick::Mix.frames(&data, 1, |x| x).collect();
        assert_eq!(mono, data.to_vec());
    }
}
