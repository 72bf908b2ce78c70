// PinnField: exact terminal / initial conditions of the output transforms,
// seed-determined initialisation, and the TorchScript export round trip
// (C++ torch::jit::load and, when available, Python's torch.jit.load).
#include <cstdio>
#include <fstream>

#include <gtest/gtest.h>
#include <torch/script.h>

#include "models/field.hpp"
#include "support/test_support.hpp"

namespace pirl {
namespace {

models::FieldOptions options(models::OutputTransform out) {
  models::FieldOptions fo;
  fo.k = 2;
  fo.lower = {1.0, 1.0, 0.0};
  fo.upper = {2.0, 2.0, 1.5};
  fo.output = out;
  fo.T = 1.5;
  fo.seed = 3;
  fo.terminal.kind = models::TerminalCost::Kind::quadratic;
  fo.terminal.weights = {0.5, 0.25};
  return fo;
}

TEST(PinnField, TransformsBuildInTheConditions) {
  torch::manual_seed(0);
  auto xi = 1.0 + torch::rand({10, 2});
  models::PinnField v(options(models::OutputTransform::value_exp));
  auto at_T = v->forward(xi, torch::full({10, 1}, 1.5));
  auto expect = torch::exp(-(0.5 * xi.select(1, 0).pow(2) + 0.25 * xi.select(1, 1).pow(2))).view({-1, 1});
  EXPECT_LT((at_T - expect).abs().max().item<double>(), 1e-6);
  models::PinnField s(options(models::OutputTransform::safety_linear));
  EXPECT_LT((s->forward(xi, torch::zeros({10, 1})) - 1.0).abs().max().item<double>(), 1e-7);
}

TEST(PinnField, InitialisationDependsOnSeedOnly) {
  models::PinnField a(options(models::OutputTransform::identity));
  torch::manual_seed(123);  // torch's global generator must not matter
  models::PinnField b(options(models::OutputTransform::identity));
  auto o = options(models::OutputTransform::identity);
  o.seed = 4;
  models::PinnField c(o);
  auto pa = a->parameters(), pb = b->parameters(), pc = c->parameters();
  ASSERT_EQ(pa.size(), pb.size());
  bool differs = false;
  for (size_t i = 0; i < pa.size(); ++i) {
    EXPECT_TRUE(torch::equal(pa[i], pb[i]));
    differs = differs || !torch::equal(pa[i], pc[i]);
  }
  EXPECT_TRUE(differs);
}

class Export : public ::testing::TestWithParam<models::OutputTransform> {};

TEST_P(Export, RoundTripMatchesInMemoryModel) {
  auto fo = options(GetParam());
  fo.net.activation = Activation::tanh;
  models::PinnField field(fo);
  // Train-like perturbation so that biases are nonzero.
  {
    torch::NoGradGuard g;
    for (auto& p : field->parameters()) p.add_(0.1 * torch::sin(torch::arange(p.numel()).view(p.sizes()).to(p.dtype())));
  }
  auto dir = test::fresh_dir("export");
  auto path = (dir / "model.pt").string();
  models::export_torchscript(field, path);
  auto m = torch::jit::load(path);
  torch::manual_seed(1);
  auto xi = 1.0 + torch::rand({50, 2});
  auto t = 1.5 * torch::rand({50, 1});
  torch::NoGradGuard g;
  auto ref = field->forward(xi, t);
  auto got = m.forward({xi, t}).toTensor();
  EXPECT_LT((ref - got).abs().max().item<double>(), 1e-6);
  if (GetParam() == models::OutputTransform::value_exp) {
    auto nl = m.get_method("neg_log")({xi, t}).toTensor();
    EXPECT_LT((field->neg_log(xi, t) - nl).abs().max().item<double>(), 1e-5);
  }

  // Python, if the Debian python3-torch is installed.
  if (std::system("/usr/bin/python3 -c 'import torch' >/dev/null 2>&1") != 0) {
    GTEST_SKIP() << "python3 with torch not available; C++ round trip checked";
  }
  {
    std::ofstream py(dir / "check.py");
    py << "import sys, torch\n"
          "m = torch.jit.load(sys.argv[1])\n"
          "xi = torch.tensor([[float(v) for v in l.split(',')] for l in open(sys.argv[2]).read().split()])\n"
          "x, t = xi[:, :2], xi[:, 2:3]\n"
          "y = m(x, t)\n"
          "print('\\n'.join('%.9e' % v for v in y.view(-1).tolist()))\n";
    std::ofstream pts(dir / "points.txt");
    pts.precision(9);
    for (int64_t i = 0; i < 50; ++i)
      pts << xi[i][0].item<float>() << "," << xi[i][1].item<float>() << "," << t[i][0].item<float>() << "\n";
  }
  std::string cmd = "/usr/bin/python3 " + (dir / "check.py").string() + " " + path + " " +
                    (dir / "points.txt").string() + " > " + (dir / "py_out.txt").string() + " 2>&1";
  ASSERT_EQ(std::system(cmd.c_str()), 0) << test::read_text(dir / "py_out.txt");
  std::ifstream in(dir / "py_out.txt");
  for (int64_t i = 0; i < 50; ++i) {
    double v = 0;
    ASSERT_TRUE(in >> v) << test::read_text(dir / "py_out.txt");
    EXPECT_NEAR(v, ref[i][0].item<double>(), 1e-6) << i;
  }
}

INSTANTIATE_TEST_SUITE_P(Transforms, Export,
                         ::testing::Values(models::OutputTransform::identity, models::OutputTransform::value_exp,
                                           models::OutputTransform::safety_linear));

}  // namespace
}  // namespace pirl
