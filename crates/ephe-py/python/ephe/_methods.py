"""The method classes, generated from the Rust registry (``ephe::methods``) by
``python -m ephe._generate``. Do not edit: a test fails when this file and the registry
disagree. Each class builds the state of its method from keyword settings named as in the
TOML files; ``None`` leaves a setting at the library's default, which each docstring gives.
"""

from __future__ import annotations

from typing import Any, Literal

from ._optimizers import Optimizer

__all__ = ["ARS", "CMAES", "EPHE", "FD", "PGPE", "EPHEFull"]


class _EPHESettings(Optimizer):
    """The settings of EPHE and the methods that share its config."""

    def __init__(
        self,
        initial_mean: Any,
        initial_std: Any,
        *,
        baseline: Any = None,
        bounds: Any = None,
        elite: int | None = None,
        minimize: bool | None = None,
        mirrored: bool | None = None,
        population: int | None = None,
        seed: int | None = None,
        sigma_estimate: Literal["new_mean", "unbiased", "old_mean"] | None = None,
        std_floor: float | None = None,
        step_size_control: bool | None = None,
        variance_learning_rate: float | None = None,
        weights: Literal["raw", "shifted", "rank"] | None = None,
        episode_seed: int = 0,
    ) -> None:
        """Builds the optimizer; None leaves a setting at its default.

        Args:
            initial_mean: eta_0, the initial mean; its length is the number of policy parameters.
            initial_std: sigma_0, the initial standard deviation (> 0), scalar or per parameter.
            baseline: The adaptive baseline (see `ephe::baseline`): the candidates above b, at most
                K, weighted R_k - b, instead of the K best weighted R_k. None (the default): the
                paper's fixed K. Diagonal EPHE only; `weights` must then be `raw`. Default: None.
            bounds: Box bounds on the candidates (clipped; see `ephe::bounds`); none by default.
                Default: None.
            elite: K, the number of best candidates that enter the update (1 <= K <= N). The paper:
                10. Default: 10.
            minimize: Tell costs instead of returns: `tell` negates what it is given, so minimising
                f is maximising -f bit for bit; reports and stop rules then see the returns -f.
                Default: False.
            mirrored: Mirrored sampling (default false): the candidates come in pairs 2p, 2p + 1 =
                eta +- sigma z_p with one z_p ~ N(0, I) per pair (Brockhoff, Auger, Hansen, Arnold,
                Hohm 2010, "Mirrored sampling and sequential selection for evolution strategies";
                the antithetic pairs of ARS and PGPE), so the sample's mean is exactly eta and a
                step along one direction is judged by both its signs; N must be even [our extension;
                issue 20]. Diagonal EPHE only. Default: False.
            population: N, candidates per generation (>= 1). The paper: 20. Default: 20.
            seed: Seed of the candidate sampling streams. Default: 0.
            sigma_estimate: How sigma is re-estimated (default: the paper's, around the new mean).
                Default: "new_mean".
            std_floor: Lower bound on each sigma after an update (finite and > 0; default 1e-12). It
                only guards against a collapse to exactly 0 (K = 1, or identical elites), which
                would make the state invalid; the paper has none. Default: 1e-12.
            step_size_control: Cumulative step-size adaptation on top of Eq. 9 (default false, the
                paper's EPHE): every sigma_i is multiplied by CMA-ES's step-size factor exp((c_sigma
                / d_sigma) (||p_sigma|| / E||N(0, I)|| - 1)), with the evolution path p_sigma of the
                mean's steps in units of the old sigma (Hansen's tutorial, Eqs. 43-44, with C = diag
                sigma^2 and mu_eff = 1 / sum w^^2 of the normalised weights), so that sigma grows
                while the mean travels in one direction and shrinks when it circles [our extension;
                issue 13]. A generation in which at most one candidate enters the update (K = 1, or
                the baseline's corner cases) applies no factor and leaves the path as it is.
                Diagonal EPHE only. Default: False.
            variance_learning_rate: c_v in (0, 1], how far each variance moves towards its new
                estimate: sigma_i'^2 = (1 - c_v) sigma_i^2 + c_v s_i^2, with s_i^2 the estimate of
                Eq. 9 (or of `sigma_estimate`), before step-size control (default 1: the paper's,
                which replaces sigma by its estimate). From K candidates each s_i^2 scatters by
                about sqrt(2 / mu_eff) of itself, so with c_v = 1 the stds take a multiplicative
                random walk; a smaller c_v averages the estimates over about 1 / c_v generations.
                This is the smoothed update of the cross-entropy method (de Boer, Kroese, Mannor,
                Rubinstein 2005, "A tutorial on the cross-entropy method", its smoothed updating)
                and, with `sigma_estimate = "old_mean"`, the rank-mu update of sep-CMA-ES (Ros and
                Hansen 2008) [our extension; issue 20]. Diagonal EPHE only. Default: 1.0.
            weights: How returns become weights (default: raw, as in the paper). Default: "raw".
            episode_seed: root of the candidates' episode seeds (default 0).
        """
        super().__init__(
            initial_mean=initial_mean,
            initial_std=initial_std,
            baseline=baseline,
            bounds=bounds,
            elite=elite,
            minimize=minimize,
            mirrored=mirrored,
            population=population,
            seed=seed,
            sigma_estimate=sigma_estimate,
            std_floor=std_floor,
            step_size_control=step_size_control,
            variance_learning_rate=variance_learning_rate,
            weights=weights,
            episode_seed=episode_seed,
        )


class EPHE(_EPHESettings):
    """EPHE (Wang, Uchibe and Doya 2016): N candidates from a diagonal Gaussian; the K best,
    weighted by their returns, set the new mean and std (Eq. 9); no learning rate."""

    method = "ephe"


class EPHEFull(_EPHESettings):
    """EPHE with a full covariance matrix, the paper's future work: the K best's return-weighted
    covariance replaces Eq. 9's variances; the settings are EPHE's."""

    method = "ephe_full"


class PGPE(Optimizer):
    """PGPE (Sehnke et al. 2010): samples like EPHE, but moves mean and std along a likelihood-ratio
    gradient estimate with learning rates (the EPHE paper's Eqs. 7 and 8)."""

    method = "pgpe"

    def __init__(
        self,
        initial_mean: Any,
        initial_std: Any,
        learning_rate_mean: Any,
        learning_rate_std: Any,
        *,
        bounds: Any = None,
        minimize: bool | None = None,
        population: int | None = None,
        seed: int | None = None,
        std_floor: float | None = None,
        symmetric: bool | None = None,
        episode_seed: int = 0,
    ) -> None:
        """Builds PGPE; None leaves a setting at its default.

        Args:
            initial_mean: eta_0, the initial mean.
            initial_std: sigma_0, the initial standard deviation (> 0), scalar or per parameter.
            learning_rate_mean: alpha_eta (> 0), scalar or per parameter; required (no default: it
                depends on the task's scale).
            learning_rate_std: alpha_sigma (> 0), scalar or per parameter; required.
            bounds: Box bounds on the candidates (clipped; see `ephe::bounds`); none by default.
                Default: None.
            minimize: Tell costs instead of returns: `tell` negates what it is given, so minimising
                f is maximising -f bit for bit; reports and stop rules then see the returns -f.
                Default: False.
            population: N, candidates per generation (>= 1; even with symmetric sampling). The
                paper: 20. Default: 20.
            seed: Seed of the candidate sampling streams. Default: 0.
            std_floor: Lower bound on each sigma after an update (> 0; default 1e-3, TASKS.md
                section 4). Default: 0.001.
            symmetric: Sample in pairs eta +- epsilon (Sehnke et al. 2010); default off, as in the
                paper. Default: False.
            episode_seed: root of the candidates' episode seeds (default 0).
        """
        super().__init__(
            initial_mean=initial_mean,
            initial_std=initial_std,
            learning_rate_mean=learning_rate_mean,
            learning_rate_std=learning_rate_std,
            bounds=bounds,
            minimize=minimize,
            population=population,
            seed=seed,
            std_floor=std_floor,
            symmetric=symmetric,
            episode_seed=episode_seed,
        )


class FD(Optimizer):
    """Finite-difference policy gradient (Peters and Schaal 2008, section 3.1): N uniform
    perturbations in (-b, b), a least-squares gradient estimate, a step of theta along it."""

    method = "fd"

    def __init__(
        self,
        initial_mean: Any,
        perturbation: Any,
        learning_rate: Any,
        *,
        bounds: Any = None,
        minimize: bool | None = None,
        population: int | None = None,
        seed: int | None = None,
        episode_seed: int = 0,
    ) -> None:
        """Builds FD; None leaves a setting at its default.

        Args:
            initial_mean: theta_0, the initial parameters.
            perturbation: b (> 0): each perturbation coordinate is drawn from U(-b_i, b_i); scalar
                or per parameter.
            learning_rate: alpha (> 0), scalar or per parameter.
            bounds: Box bounds on the candidates (clipped; see `ephe::bounds`); none by default.
                Default: None.
            minimize: Tell costs instead of returns: `tell` negates what it is given, so minimising
                f is maximising -f bit for bit; reports and stop rules then see the returns -f.
                Default: False.
            population: N, perturbations per generation (>= 1). The paper: 20. Default: 20.
            seed: Seed of the perturbation streams. Default: 0.
            episode_seed: root of the candidates' episode seeds (default 0).
        """
        super().__init__(
            initial_mean=initial_mean,
            perturbation=perturbation,
            learning_rate=learning_rate,
            bounds=bounds,
            minimize=minimize,
            population=population,
            seed=seed,
            episode_seed=episode_seed,
        )


class CMAES(Optimizer):
    """CMA-ES (Hansen's tutorial, arXiv:1604.00772) with the active covariance update and pycma's
    lazy eigendecomposition; sep-CMA-ES (Ros and Hansen 2008) with diagonal = true."""

    method = "cmaes"

    def __init__(
        self,
        initial_mean: Any,
        initial_std: Any,
        *,
        active: bool | None = None,
        bounds: Any = None,
        decomposition_wait: float | None = None,
        diagonal: bool | None = None,
        minimize: bool | None = None,
        population: int | None = None,
        seed: int | None = None,
        episode_seed: int = 0,
    ) -> None:
        """Builds CMAES; None leaves a setting at its default.

        Args:
            initial_mean: m_0, the initial mean.
            initial_std: The initial standard deviation per parameter: sigma_0 = its mean, and C_0 =
                diag((std_i / sigma_0)^2), so that the first samples have these stds.
            active: The active covariance update, with negative weights for the lambda - mu worst
                candidates (default `true`); `false` is the positive-only update. Default: True.
            bounds: Box bounds on the candidates (clipped; see `ephe::bounds`); none by default.
                Default: None.
            decomposition_wait: Generations that must pass between two eigendecompositions of C
                (finite, >= 0; default pycma's `1 / (10 n (c_1 + c_mu))` below 64 dimensions,
                purecma's `0.5 / (n (c_1 + c_mu))` from 64 on, see the module doc); 0 decomposes
                every generation. Ignored by sep-CMA-ES. Default: None.
            diagonal: sep-CMA-ES (Ros and Hansen 2008): a diagonal C with the faster learning rates
                c_1 and c_mu times (n + 2) / 3; O(n) per candidate (default `false`: the full C).
                Default: False.
            minimize: Tell costs instead of returns: `tell` negates what it is given, so minimising
                f is maximising -f bit for bit; reports and stop rules then see the returns -f.
                Default: False.
            population: lambda, candidates per generation (>= 2; default 4 + floor(3 ln n)).
                Default: None.
            seed: Seed of the candidate sampling streams. Default: 0.
            episode_seed: root of the candidates' episode seeds (default 0).
        """
        super().__init__(
            initial_mean=initial_mean,
            initial_std=initial_std,
            active=active,
            bounds=bounds,
            decomposition_wait=decomposition_wait,
            diagonal=diagonal,
            minimize=minimize,
            population=population,
            seed=seed,
            episode_seed=episode_seed,
        )


class ARS(Optimizer):
    """Augmented Random Search (Mania, Guy and Recht 2018): N antithetic pairs theta +- nu delta;
    the best b directions by max(r+, r-) step theta by alpha / (b sigma_R) sum (r+ - r-) delta."""

    method = "ars"

    def __init__(
        self,
        initial_mean: Any,
        *,
        directions: int | None = None,
        minimize: bool | None = None,
        noise: float | None = None,
        seed: int | None = None,
        step_size: float | None = None,
        top: int | None = None,
        episode_seed: int = 0,
    ) -> None:
        """Builds ARS; None leaves a setting at its default.

        Args:
            initial_mean: theta_0, the initial parameters (the paper starts from 0).
            directions: N, directions per generation (>= 1); each is evaluated twice, so a
                generation has 2N candidates. Default: 8.
            minimize: Tell costs instead of returns: `tell` negates what it is given, so minimising
                f is maximising -f bit for bit; reports and stop rules then see the returns -f.
                Default: False.
            noise: nu (> 0), the standard deviation of the exploration noise. Default: 0.03.
            seed: Seed of the direction streams. Default: 0.
            step_size: alpha (> 0), the step size. Default: 0.02.
            top: b, the best directions that enter the update (1 <= b <= N); None (the default)
                keeps all N (the paper's V1 and V2; b < N is V1-t and V2-t). Default: None.
            episode_seed: root of the candidates' episode seeds (default 0).
        """
        super().__init__(
            initial_mean=initial_mean,
            directions=directions,
            minimize=minimize,
            noise=noise,
            seed=seed,
            step_size=step_size,
            top=top,
            episode_seed=episode_seed,
        )
