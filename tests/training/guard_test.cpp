// Non-finite values in training are reported where they first arise (the
// step, the loss term, the point or dataset line, the coefficient), as a
// RuntimeFailure (exit 1).
#include <gtest/gtest.h>

#include "core/error.hpp"
#include "support/test_support.hpp"
#include "training/tiny_problem.hpp"

namespace pirl {
namespace {

using namespace test::tiny;

// A cost that overflows float32 makes the PDE residual infinite at step 0:
// reported with the step, the point and the coefficient, as a RuntimeFailure.
void non_finite_residual_is_located() {
  auto d = domain(1e300);
  auto ds = data(d);
  for (auto& r : ds.rows) r.value = 0.5;  // any positive data; the PDE term fails first
  auto o = options();
  o.checkpoint_every = 0;
  try {
    training::train(d, ds, o, ctx());
    ADD_FAILURE() << "no failure";
  } catch (const RuntimeFailure& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("non-finite loss at Adam step 0"), std::string::npos) << m;
    EXPECT_NE(m.find("the PDE residual is"), std::string::npos) << m;
    EXPECT_NE(m.find("at collocation point 0 (xi = ["), std::string::npos) << m;
    EXPECT_NE(m.find("the coefficient r(xi) there is inf"), std::string::npos) << m;
  }
}

// A data row whose value overflows float32 makes only the data term
// non-finite: the message names the row of the dataset file.
void non_finite_data_term_names_the_row() {
  auto d = domain();
  auto ds = data(d);
  ds.source = "data.csv";
  for (size_t i = 0; i < ds.rows.size(); ++i) ds.rows[i].source_line = int64_t(i) + 2;
  ds.rows[3].value = 1e300;  // ξ = 1.25 at t = 0, line 5 of the file
  auto o = options();
  o.protocol = training::Protocol::paper;
  o.interior_t = {0.0, 1.0};
  o.data_loss = training::DataLoss::mse;
  o.anchors = false;
  o.checkpoint_every = 0;
  try {
    training::train(d, ds, o, ctx());
    ADD_FAILURE() << "no failure";
  } catch (const RuntimeFailure& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("the data term is not finite at data.csv:5"), std::string::npos) << m;
  }
}

TEST(TrainGuard, NonFiniteLossTermsAreLocated) {
  {
    SCOPED_TRACE("PDE residual");
    non_finite_residual_is_located();
  }
  {
    SCOPED_TRACE("data term");
    non_finite_data_term_names_the_row();
  }
}

}  // namespace
}  // namespace pirl
