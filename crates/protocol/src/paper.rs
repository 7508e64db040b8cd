//! The paper's Table 1 (`deep-koopman-dmp.tex`, table `errortable`: "Comparison of errors for
//! aDMD and polynomial eDMD"), the one copy of its values every report compares with.

/// A method of the paper's Table 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperMethod {
    /// The paper's aDMD.
    Admd,
    /// Polynomial eDMD of degree 3.
    Pedmd3,
    /// Polynomial eDMD of degree 4.
    Pedmd4,
}

impl PaperMethod {
    /// The paper's method of a polynomial eDMD degree (`None`: the paper has no such row).
    #[must_use]
    pub fn pedmd(degree: usize) -> Option<Self> {
        match degree {
            3 => Some(Self::Pedmd3),
            4 => Some(Self::Pedmd4),
            _ => None,
        }
    }
}

/// The paper's Table 1 values of `method`, in its order: single `E_pred`, single `E_lin`,
/// noisy `E_pred`, noisy `E_lin` (average error per trajectory; copied from the table, 7
/// significant digits as printed).
#[must_use]
pub fn paper_table1(method: PaperMethod) -> [f64; 4] {
    match method {
        PaperMethod::Admd => [0.024_239_9, 0.068_166_4, 0.056_191_6, 684.557_7],
        PaperMethod::Pedmd3 => [0.196_126_3, 1360.897, 0.551_636_4, 4082.349],
        PaperMethod::Pedmd4 => [0.029_222_2, 5407.519, 0.070_516_6, 7291.988],
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_table_is_the_papers() {
        // Values read off `deep-koopman-dmp.tex`, table `errortable`.
        assert_eq!(paper_table1(PaperMethod::Admd)[0], 0.0242399);
        assert_eq!(paper_table1(PaperMethod::Admd)[3], 684.5577);
        assert_eq!(paper_table1(PaperMethod::Pedmd3)[1], 1360.897);
        assert_eq!(paper_table1(PaperMethod::Pedmd4)[2], 0.0705166);
        assert_eq!(PaperMethod::pedmd(4), Some(PaperMethod::Pedmd4));
        assert_eq!(PaperMethod::pedmd(5), None);
    }
}
