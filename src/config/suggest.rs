//! Closest-name suggestions for typos in keys, variants and DBC names: a
//! leaf every loader can call, so each error can say "did you mean …".

/// The candidate a typo most likely meant: case-insensitive edit distance,
/// accepted only when it is small relative to the name, so that a wild
/// guess is not presented as a suggestion.
pub fn closest(wanted: &str, candidates: &[String]) -> Option<String> {
    let wanted_lower = wanted.to_lowercase();
    let limit = (wanted.chars().count() / 3).max(2);
    candidates
        .iter()
        .map(|c| (edit_distance(&wanted_lower, &c.to_lowercase()), c))
        .filter(|&(d, _)| d <= limit)
        .min_by_key(|&(d, _)| d)
        .map(|(_, c)| c.clone())
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut diagonal = row[0];
        row[0] = i + 1;
        for (j, &cb) in b.iter().enumerate() {
            let next = (diagonal + usize::from(ca != cb))
                .min(row[j] + 1)
                .min(row[j + 1] + 1);
            diagonal = row[j + 1];
            row[j + 1] = next;
        }
    }
    row[b.len()]
}

/// Up to `max` candidates near `wanted`, nearest first (the same distance
/// rule as [`closest`]), for an error that lists the close names.
pub fn close_names(wanted: &str, candidates: &[String], max: usize) -> Vec<String> {
    let wanted_lower = wanted.to_lowercase();
    let limit = (wanted.chars().count() / 3).max(2);
    let mut near: Vec<(usize, &String)> = candidates
        .iter()
        .map(|c| (edit_distance(&wanted_lower, &c.to_lowercase()), c))
        .filter(|&(d, _)| d <= limit)
        .collect();
    near.sort_by_key(|&(d, _)| d);
    near.into_iter().take(max).map(|(_, c)| c.clone()).collect()
}
