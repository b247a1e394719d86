//! Calendar dates, through `jiff`: the ISO dates a calibration file carries,
//! the UTC date of a frame timestamp, and the UTC stamp recordings are named
//! by. Frame timestamps are nanoseconds since the Unix epoch.

use jiff::Timestamp;
use jiff::civil::Date;

const EPOCH: Date = jiff::civil::date(1970, 1, 1);

/// Days since 1970-01-01 of a date written exactly `YYYY-MM-DD`; `None`
/// for anything else, an impossible day (`2026-02-31`) included.
pub fn days_from_iso_date(text: &str) -> Option<i64> {
    let date = Date::strptime("%Y-%m-%d", text).ok()?;
    // strptime is lenient about widths; the file format is not.
    if date.to_string() != text {
        return None;
    }
    Some(date.duration_since(EPOCH).as_secs() / 86_400)
}

fn timestamp(t_ns: u64) -> Timestamp {
    Timestamp::from_nanosecond(i128::from(t_ns))
        .expect("u64 nanoseconds end in 2554, inside jiff's range")
}

/// `YYYY-MM-DD` (UTC) of a frame timestamp.
pub fn utc_date(t_ns: u64) -> String {
    timestamp(t_ns).strftime("%Y-%m-%d").to_string()
}

/// `YYYYMMDDTHHMMSSZ` of a frame timestamp: sorts by time, safe in a file name.
pub fn utc_stamp(t_ns: u64) -> String {
    timestamp(t_ns).strftime("%Y%m%dT%H%M%SZ").to_string()
}

/// `YYYY-MM-DDTHH:MM:SS.mmmZ` (RFC 3339, UTC, milliseconds) of a timestamp.
pub fn utc_rfc3339(t_ns: u64) -> String {
    timestamp(t_ns)
        .strftime("%Y-%m-%dT%H:%M:%S%.3fZ")
        .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_stamps_are_utc_with_milliseconds() {
        // 1 767 225 600 s = 2026-01-01T00:00:00Z; 1.5 s and 7 ns later.
        assert_eq!(
            utc_rfc3339(1_767_225_601_500_000_007),
            "2026-01-01T00:00:01.500Z"
        );
    }

    #[test]
    fn dates_count_days_like_the_calendar() {
        assert_eq!(days_from_iso_date("1970-01-01"), Some(0));
        assert_eq!(days_from_iso_date("2000-03-01"), Some(11_017));
        // 1 767 225 600 s = 2026-01-01T00:00:00Z.
        assert_eq!(
            days_from_iso_date("2026-01-01"),
            Some(1_767_225_600 / 86_400)
        );
        assert_eq!(days_from_iso_date("2026-13-01"), None);
        assert_eq!(days_from_iso_date("yesterday"), None);
    }

    #[test]
    fn impossible_and_misshapen_dates_are_refused() {
        for bad in [
            "2026-02-31",
            "2026-01-011",
            "2026-1-1",
            "20260101",
            "+002026-01-01",
            "2026-01-01T00:00",
            " 2026-01-01",
            "",
        ] {
            assert_eq!(days_from_iso_date(bad), None, "{bad:?}");
        }
        assert_eq!(days_from_iso_date("2024-02-29"), Some(19_782));
        assert_eq!(days_from_iso_date("2023-02-29"), None);
    }

    #[test]
    fn iso_dates_invert_days_from_iso_date() {
        for d in [
            "1970-01-01",
            "2000-02-29",
            "2026-01-01",
            "2026-12-13",
            "2100-03-01",
        ] {
            let days = days_from_iso_date(d).unwrap();
            assert_eq!(utc_date(days as u64 * 86_400_000_000_000), d);
        }
    }

    #[test]
    fn utc_stamps_are_calendar_dates() {
        assert_eq!(utc_stamp(0), "19700101T000000Z");
        assert_eq!(utc_stamp(1_767_225_600_000_000_000), "20260101T000000Z");
        assert_eq!(
            utc_stamp(951_782_400_000_000_000 + 3_723_000_000_000),
            "20000229T010203Z"
        );
    }
}
