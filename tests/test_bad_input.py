"""Every bad input gets a clear error naming the argument (issue 14's list, one test each)."""

import numpy as np
import pytest
import scipy.sparse as sp

import descriptorlqr as dl
from descriptorlqr import synthetic
from descriptorlqr.cli import main
from descriptorlqr.io import load_feedback, load_mtx, load_npz, save_feedback, save_mtx, save_npz


@pytest.fixture(scope="module")
def small():
    return synthetic.random_ode(12, unstable=[0.3], seed=0)


def _parts(n=6):
    rng = np.random.default_rng(0)
    return dict(M=sp.identity(n, format="csr"), A=-np.eye(n) + 0.1 * rng.standard_normal((n, n)),
                G=np.zeros((n, 0)), B=rng.standard_normal((n, 2)), C=rng.standard_normal((1, n)))


@pytest.mark.parametrize("tol", [1.5, 1.0, 0.0, -1e-3, np.nan, "1e-10"])
def test_tol_must_lie_in_0_1(small, tol):
    with pytest.raises(dl.ControlArgument, match="tol must be a number in"):
        small.lqr(tol=tol)


@pytest.mark.parametrize("lam", ["1", 0.0, -1.0, np.inf, np.nan, True, [1.0]])
def test_lam_must_be_positive_and_finite(small, lam):
    with pytest.raises(dl.ControlArgument, match="lam must be a positive finite number"):
        small.lqr(lam=lam)


@pytest.mark.parametrize("maxiter", [0, -3, 2.5, True])
def test_maxiter_must_be_a_positive_integer(small, maxiter):
    with pytest.raises(dl.ControlArgument, match="maxiter must be an integer >= 1"):
        small.lqr(method="radi", maxiter=maxiter)


@pytest.mark.parametrize("factor", ["yes", "Auto", 1, None])
def test_factor_must_be_auto_true_or_false(small, factor):
    with pytest.raises(dl.ControlArgument, match="factor must be 'auto', True or False"):
        small.lqr(lam=1.0, factor=factor)


@pytest.mark.parametrize("method", ["radi", "newton-adi"])
def test_maxiter_is_honoured_by_both_methods(small, method):
    with pytest.raises(dl.ConvergenceError) as info:
        small.lqr(method=method, maxiter=2)
    h = info.value.history
    assert (h.steps[0]["adi_steps"] <= 2) if method == "radi" else (len(h.steps) <= 2)


def test_options_a_method_does_not_use_are_rejected(small):
    with pytest.raises(dl.ControlArgument, match=r"shifts='hamiltonian' is not a strategy of method='newton-adi'"):
        small.lqr(method="newton-adi", shifts="hamiltonian")
    with pytest.raises(dl.ControlArgument, match=r"shifts='projection' is not a strategy of method='radi'"):
        small.lqr(method="radi", shifts="projection")
    with pytest.raises(dl.ControlArgument, match=r"\['adi_tol'\] are not used by method='radi'"):
        small.lqr(method="radi", adi_tol=1e-3)
    with pytest.raises(dl.ControlArgument, match=r"method='auto' chose 'dense'"):
        small.lqr(adi_tol=1e-3)
    with pytest.raises(dl.ControlArgument, match="unexpected keyword argument 'maxiter_radi'.*keyword-only: lam, Qy"):
        small.lqr(method="radi", maxiter_radi=10)
    with pytest.raises(dl.ControlArgument, match="computes its own start"):
        small.lqr(method="radi", K0=np.zeros((2, 12)))
    with pytest.raises(dl.ControlArgument, match="method must be one of"):
        small.lqr(method="newton")
    with pytest.raises(dl.ControlArgument, match="on_failure"):
        small.lqr(on_failure="ignore")
    with pytest.raises(dl.ControlArgument, match="open left half-plane"):
        small.lqr(method="radi", shifts=[-1.0, 0.5])


@pytest.mark.parametrize("name", ["M", "A", "B", "C"])
def test_complex_matrices_are_rejected(name):
    parts = _parts()
    parts[name] = parts[name] * (1 + 1e-3j) if name != "M" else parts[name] * (1 + 1e-3j)
    with pytest.raises(dl.ControlArgument, match=f"{name} has complex entries"):
        dl.DescriptorSystem(**parts)


def test_complex_K0_is_rejected(small):
    with pytest.raises(dl.ControlArgument, match="K0 has complex entries"):
        small.lqr(method="newton-adi", K0=np.zeros((2, 12), complex) + 1j)


def test_indefinite_mass_is_rejected():
    parts = _parts()
    parts["M"] = sp.diags(np.r_[np.ones(5), -1.0]).tocsr()
    with pytest.raises(dl.ControlArgument, match="M must be symmetric positive definite, but 1 of 6 pivots"):
        dl.DescriptorSystem(**parts)


@pytest.mark.parametrize("name, shape", [("B", (6, 0)), ("C", (0, 6))])
def test_empty_input_or_output_is_rejected(name, shape):
    parts = _parts()
    parts[name] = np.zeros(shape)
    with pytest.raises(dl.ControlDimension, match=f"{name} must have at least one"):
        dl.DescriptorSystem(**parts)


@pytest.mark.parametrize("budget", [-1, 0, "1GB", float("inf"), True, 0.5])
def test_memory_budget_must_be_a_finite_number_of_bytes(budget):
    with pytest.raises(dl.ControlArgument, match=r"memory_budget must be a finite number of bytes \(at least 1\)"):
        dl.DescriptorSystem(**_parts(), memory_budget=budget)


def test_nan_in_Bw_and_W_is_named(small):
    Bw = np.ones((12, 1))
    Bw[3] = np.nan
    with pytest.raises(dl.ControlArgument, match="Bw has non-finite"):
        small.lqe(Bw=Bw)
    with pytest.raises(dl.ControlArgument, match="W has non-finite"):
        small.lyap(Bw)
    with pytest.raises(dl.ControlDimension, match="Bw must have 12 rows"):
        small.lqe(Bw=np.ones((5, 1)))


def test_inputs_are_copied_and_never_modified():
    parts = _parts()
    A = sp.csr_matrix((np.array([2.0, -1.0]), np.array([1, 0]), np.r_[0, 2, 2, 2, 2, 2, 2]), shape=(6, 6))
    A.has_sorted_indices = False
    parts["A"] = A - sp.identity(6)
    unsorted = sp.csr_matrix(parts["A"], copy=True)
    indices, data = unsorted.indices.copy(), unsorted.data.copy()
    parts["A"] = unsorted
    B = parts["B"]
    sys = dl.DescriptorSystem(**parts)
    assert np.array_equal(unsorted.indices, indices) and np.array_equal(unsorted.data, data)  # not canonicalised
    B[0, 0] = 99.0
    assert sys.B[0, 0] != 99.0  # a copy
    assert sys.A.data is not unsorted.data


def test_truncated_matrix_market_files_name_the_file(tmp_path):
    """A file cut inside a number used to crash the interpreter inside scipy.io.mmread."""
    K = np.random.default_rng(0).standard_normal((2, 5))
    path = save_feedback(K, tmp_path / "K.mtx")
    text = path.read_text()
    cut = tmp_path / "cut.mtx"
    cut.write_text(text[: text.rindex("e") + 1])  # ends in "…e"
    with pytest.raises(dl.ControlArgument, match=r"cut\.mtx is not a valid Matrix Market file \(K\)"):
        load_feedback(cut)
    middle = tmp_path / "middle.mtx"
    lines = text.splitlines()
    lines[3] = lines[3][: lines[3].index("e") + 1]  # a number cut short in the middle of the file
    middle.write_text("\n".join(lines) + "\n")
    with pytest.raises(dl.ControlArgument, match="an entry is not a number"):
        load_feedback(middle)
    short = tmp_path / "short.mtx"
    short.write_text("\n".join(lines[:-2]) + "\n")
    with pytest.raises(dl.ControlArgument, match="entries where the size line announces 10"):
        load_feedback(short)
    garbage = tmp_path / "garbage.mtx"
    garbage.write_text("hello\n")
    with pytest.raises(dl.ControlArgument, match="banner"):
        load_feedback(garbage)


def test_matrix_market_files_are_read_by_the_rules_of_the_format(tmp_path):
    """A header the entries contradict is refused: SciPy's reader would double, round or misread them."""
    def write(name, text):
        (tmp_path / name).write_text(text)
        return tmp_path / name

    lower = "%%MatrixMarket matrix coordinate real symmetric\n3 3 4\n1 1 2.0\n2 1 0.5\n2 2 3.0\n3 3 1.0\n"
    assert np.array_equal(load_feedback(write("lower.mtx", lower)),
                          [[2.0, 0.5, 0.0], [0.5, 3.0, 0.0], [0.0, 0.0, 1.0]])
    both = lower.replace("3 3 4\n", "3 3 5\n") + "1 2 0.5\n"  # both triangles: 0.5 would be read as 1.0
    above = r"both\.mtx .*'symmetric'.* line 7 \('1 2 0\.5'\) is above the diagonal"
    with pytest.raises(dl.ControlArgument, match=above):
        load_feedback(write("both.mtx", both))
    skew = "%%MatrixMarket matrix coordinate real skew-symmetric\n2 2 2\n2 1 1.0\n1 1 1.0\n"
    with pytest.raises(dl.ControlArgument, match="on or above the diagonal"):
        load_feedback(write("skew.mtx", skew))
    with pytest.raises(dl.ControlArgument, match="must be square"):
        load_feedback(write("rect.mtx", "%%MatrixMarket matrix coordinate real symmetric\n2 3 1\n1 1 1.0\n"))
    integer = "%%MatrixMarket matrix array integer general\n2 1\n3\n1.2969\n"
    with pytest.raises(dl.ControlArgument, match=r"says 'integer', but line 4 holds '1\.2969'"):
        load_feedback(write("integer.mtx", integer))
    assert np.array_equal(load_feedback(write("whole.mtx", integer.replace("1.2969", "-2"))), [[3.0], [-2.0]])
    full = "%%MatrixMarket matrix array real general\n2 1\n1.0\n1.25e-03\n"
    assert load_feedback(write("full.mtx", full))[1, 0] == 1.25e-3
    with pytest.raises(dl.ControlArgument, match=r"cut1\.mtx .*does not end with a newline.*'1\.25e-0'.*cut short"):
        load_feedback(write("cut1.mtx", full[:-2]))  # cut inside the last number: 1.25e-0 parses, 1000x off


def test_malformed_system_files_name_the_file(tmp_path, small):
    save_mtx(small, tmp_path / "ode_")
    A = tmp_path / "ode_A.mtx"
    lines = A.read_text().splitlines()
    A.write_text("\n".join(lines[:-1] + [lines[-1].replace(lines[-1].split()[0], "99")]) + "\n")
    with pytest.raises(dl.ControlArgument, match=r"ode_A\.mtx .*index is not an integer in 1\.\.12"):
        load_mtx(tmp_path / "ode_")
    path = save_npz(small, tmp_path / "ode")  # returns the path it wrote, with the suffix numpy adds
    assert path == tmp_path / "ode.npz" and path.exists()
    assert load_npz(path).n_v == 12
    data = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(dl.ControlArgument, match=r"cut\.npz is not a readable \.npz file"):
        load_npz(tmp_path / "cut.npz")
    np.savez(tmp_path / "other.npz", x=np.ones(3))
    with pytest.raises(dl.ControlArgument, match="lacks the arrays"):
        load_npz(tmp_path / "other.npz")


def test_cli_errors_are_one_line_with_exit_code_2(tmp_path, capsys):
    rc = main(["lqr", "--level", "0", "--out", "/dev/null/lqr"])  # checked before the model is built
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "cannot write the output file /dev/null/lqr/K.npz" in err
    rc = main(["lqr", "--level", "0", "--lam", "-1", "--out", str(tmp_path)])  # python-control's TypeError
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "lam must be a positive finite number" in err
    bad = tmp_path / "bad.mtx"
    bad.write_text("%%MatrixMarket matrix array real general\n2 1\n1.0\n2.0e")
    rc = main(["simulate", "--level", "0", "--K", str(bad), "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "bad.mtx is not a valid Matrix Market file" in err


def test_cli_rejects_an_unstable_time_step(tmp_path, capsys):
    rc = main(["simulate", "--level", "0", "--re", "100", "--scheme", "imex", "--dt", "0.25", "--T", "1",
               "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "exceeds the step that resolves the convection of the IMEX scheme" in err


def _calls(sys):
    """Every public entry point, called with a keyword it does not take."""
    import descriptorlqr.compensator as comp
    from descriptorlqr.flows.simulate import simulate

    K = np.zeros((sys.ninputs, sys.n_v))
    return {
        "lqr": lambda **kw: dl.lqr(sys, **kw),
        "care": lambda **kw: dl.care(sys, **kw),
        "lqe": lambda **kw: dl.lqe(sys, **kw),
        "lqg": lambda **kw: comp.lqg(sys, **kw),
        "lyap": lambda **kw: dl.lyap(sys, sys.C.T, **kw),
        "bernoulli": lambda **kw: dl.bernoulli(sys, **kw),
        "stabilize": lambda **kw: dl.stabilize(sys, **kw),
        "lqr_dense": lambda **kw: dl.lqr_dense(sys, **kw),
        "verify": lambda **kw: dl.verify(sys, K, **kw),
        "finite_eigs": lambda **kw: dl.finite_eigs(sys, **kw),
        "unstable_eigenpairs": lambda **kw: dl.unstable_eigenpairs(sys, **kw),
        "von_karman": lambda **kw: dl.von_karman(level=0, **kw),
        "simulate": lambda **kw: simulate(None, **kw),
        "DescriptorSystem": lambda **kw: dl.DescriptorSystem(sys.M, sys.A, sys.G, sys.B, sys.C, **kw),
        "sys.lyap": lambda **kw: sys.lyap(sys.C.T, **kw),
        "sys.stabilize": lambda **kw: sys.stabilize(**kw),
    }


@pytest.mark.parametrize("name", list(_calls(synthetic.random_ode(4, seed=0))))
def test_an_unknown_option_raises_control_argument_naming_it(small, name):
    """No function swallows or mistypes an option: ``tolerance`` (for ``tol``) is refused by name,
    before any work is done (``von_karman`` builds no mesh, ``simulate`` needs no model)."""
    with pytest.raises(dl.ControlArgument, match="tolerance"):
        _calls(small)[name](tolerance=1e-8)


def test_an_option_of_another_method_is_named_with_the_method(small):
    with pytest.raises(dl.ControlArgument, match=r"\['adi_tol'\] are not used by method='radi'"):
        small.lqr(method="radi", adi_tol="exact")


def test_the_dense_method_takes_exactly_its_options(small):
    with pytest.raises(dl.ControlArgument, match="search_shifts"):
        small.lqr(method="dense", search_shifts=[1 + 1j])
    res = small.lqr(method="dense", factor=False)  # honoured: no factor returned, still certified
    assert res.S is None and res.history.converged and res.history.certified_residual <= 1e-10


def test_a_shift_that_is_not_a_finite_number_is_named(small):
    for sigma in (float("nan"), "0.5", None):
        with pytest.raises(dl.ControlArgument, match="sigma must be a finite complex number"):
            small.eigs(k=2, sigma=sigma)


@pytest.mark.parametrize("build", ["von_karman", "cylinder"])
def test_a_reynolds_number_given_as_text_is_named(build):
    with pytest.raises(dl.ControlArgument, match="Re must be a number, got '300'"):
        getattr(dl, build)(level=0, Re="300")


def test_a_riccati_checkpoint_of_another_system_is_refused(tmp_path):
    """A checkpoint of another system of the same shape was resumed and ended in 'certified residual 2.8e+05'."""
    ck = tmp_path / "radi.npz"
    first, other = synthetic.random_index2(40, 8, seed=1), synthetic.random_index2(40, 8, seed=2)
    with pytest.warns(RuntimeWarning):
        first.lqr(method="radi", maxiter=2, factor=False, checkpoint=ck, on_failure="warn")
    assert ck.exists()
    with pytest.raises(dl.ControlArgument, match=r"radi\.npz was written for another system or weight"):
        other.lqr(method="radi", factor=False, checkpoint=ck)
    with pytest.raises(dl.ControlArgument, match="another system or weight"):  # the same system, another weight
        first.lqr(method="radi", factor=False, checkpoint=ck, R=2.0)
    assert first.lqr(method="radi", factor=False, checkpoint=ck).history.K0_source == "checkpoint"


@pytest.mark.parametrize(("weights", "name"), [({"lam": 1e300}, "lam"), ({"Q": 1e200 * np.eye(12)}, "Q"),
                                               ({"Qy": np.diag([1e160, 1.0, 1.0])}, "Qy")])
def test_a_weight_beyond_double_precision_is_named(small, weights, name):
    """lam=1e300 used to end in slycot's text or an 'ill-conditioned' verdict: its residual's squares overflow."""
    for method in ("dense", "radi"):
        with pytest.raises(dl.ControlArgument, match=f"{name}: the state weight has norm up to .* beyond 1e\\+150"):
            small.lqr(method=method, **weights)


def test_a_zero_state_weight_is_solved_densely_or_named_for_the_iterations(small):
    """Q = 0: the dense answer is the Bernoulli feedback; RADI and Newton-ADI divided by the weight's norm."""
    dense = small.lqr(np.zeros((12, 12)), method="dense")
    K0 = dl.stabilize(small)
    assert np.linalg.norm(dense.K - K0) <= 1e-10 * np.linalg.norm(K0) and dense.E.real.max() < 0
    for method in ("radi", "newton-adi"):
        with pytest.raises(dl.ControlArgument, match=f"the state weight is zero: {method} measures its residual"):
            small.lqr(np.zeros((12, 12)), method=method)


def test_a_single_array_file_is_not_taken_for_an_archive(tmp_path, small):
    one = tmp_path / "K.npy"
    np.save(one, np.ones((2, 12)))
    with pytest.raises(dl.ControlArgument, match="K.npy holds a single array \\(a .npy file\\), not an .npz archive"):
        load_npz(one)
    with pytest.raises(dl.ControlArgument, match="K.npy holds a single array"):
        dl.load_result(one)


def test_an_option_before_the_command_is_named(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--foo"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and "unrecognized arguments: --foo; the options of a command go after it" in err
