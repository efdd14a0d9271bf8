//! Joint trees given as parent lists (`parents[j]` is the parent of `j`, parents before children).

/// The children of every node, in index order.
pub fn child_lists(parents: &[Option<usize>]) -> Vec<Vec<usize>> {
    let mut out = vec![Vec::new(); parents.len()];
    for (i, p) in parents.iter().enumerate() {
        if let Some(p) = *p {
            if p < out.len() {
                out[p].push(i);
            }
        }
    }
    out
}

/// The root above node `j` (`j` itself for a root); stops at a parent index out of range.
pub fn root_of(parents: &[Option<usize>], mut j: usize) -> usize {
    let mut steps = 0;
    while let Some(p) = parents.get(j).copied().flatten() {
        if p >= parents.len() || steps > parents.len() {
            break;
        }
        j = p;
        steps += 1;
    }
    j
}

/// The nodes from `j` up to its root, `j` first.
pub fn ancestors(parents: &[Option<usize>], j: usize) -> Vec<usize> {
    let mut out = vec![j];
    let mut k = j;
    while let Some(p) = parents.get(k).copied().flatten() {
        if p >= parents.len() || out.len() > parents.len() {
            break;
        }
        out.push(p);
        k = p;
    }
    out
}

/// An order that visits every parent before its children, or None when the parent links hold a
/// cycle or point out of range.
pub fn topological_order(parents: &[Option<usize>]) -> Option<Vec<usize>> {
    let n = parents.len();
    if parents.iter().flatten().any(|&p| p >= n) {
        return None;
    }
    let children = child_lists(parents);
    let mut order = Vec::with_capacity(n);
    let mut stack: Vec<usize> = (0..n).rev().filter(|&i| parents[i].is_none()).collect();
    while let Some(i) = stack.pop() {
        order.push(i);
        stack.extend(children[i].iter().rev());
    }
    (order.len() == n).then_some(order)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn walks_and_orders_a_small_tree() {
        // 0 -> 1 -> 2, 0 -> 3; 4 is a second root
        let parents = [None, Some(0), Some(1), Some(0), None];
        assert_eq!(
            child_lists(&parents),
            vec![vec![1, 3], vec![2], vec![], vec![], vec![]]
        );
        assert_eq!(root_of(&parents, 2), 0);
        assert_eq!(root_of(&parents, 4), 4);
        assert_eq!(ancestors(&parents, 2), vec![2, 1, 0]);
        assert_eq!(topological_order(&parents), Some(vec![0, 1, 2, 3, 4]));
    }

    #[test]
    fn cycles_and_bad_links_have_no_order() {
        assert_eq!(topological_order(&[Some(1), Some(0)]), None);
        assert_eq!(topological_order(&[None, Some(7)]), None);
        // the walks stop instead of looping
        assert!(root_of(&[Some(1), Some(0)], 0) < 2);
        assert_eq!(ancestors(&[Some(1), Some(0)], 0).len(), 3);
    }
}
