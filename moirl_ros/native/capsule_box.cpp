// Capsule-box signed distance residual: the geometry and the Crocoddyl residual.

#include "capsule_box.hpp"

#include <algorithm>
#include <utility>
#include <array>
#include <cmath>
#include <limits>
#include <sstream>
#include <stdexcept>

#include <crocoddyl/core/utils/exception.hpp>
#include <pinocchio/spatial/skew.hpp>

namespace moirl_ros {

namespace {

double squaredDistanceToBox(const Eigen::Vector3d& p, const Eigen::Vector3d& h) {
  double g = 0.0;
  for (int i = 0; i < 3; ++i) {
    const double e = std::abs(p[i]) - h[i];
    if (e > 0.0) g += e * e;
  }
  return g;
}

}  // namespace

SegmentBoxResult segmentBoxDistance(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                    const Eigen::Vector3d& h) {
  const Eigen::Vector3d d = b - a;
  SegmentBoxResult res;

  // --- Penetration test first: f(t) = max over the six lines s p_i(t) - h_i is the signed
  // distance wherever it is <= 0. Deciding on f rather than on g = 0 below is what makes
  // a segment ending exactly on a face robust to rounding.
  std::array<double, 6> c, m;  // line k = 2 i + (s < 0): c_k + m_k t
  for (int i = 0; i < 3; ++i) {
    c[2 * i] = a[i] - h[i];
    m[2 * i] = d[i];
    c[2 * i + 1] = -a[i] - h[i];
    m[2 * i + 1] = -d[i];
  }
  auto f = [&](double t) {
    double v = -std::numeric_limits<double>::infinity();
    for (int k = 0; k < 6; ++k) v = std::max(v, c[k] + m[k] * t);
    return v;
  };
  // f is convex piecewise linear: its minimum is at an end or where two lines cross.
  double best_f = f(0.0), best_t = 0.0;
  {
    const double v = f(1.0);
    if (v < best_f) {
      best_f = v;
      best_t = 1.0;
    }
  }
  for (int j = 0; j < 6; ++j) {
    for (int k = j + 1; k < 6; ++k) {
      if (m[j] == m[k]) continue;
      const double t = (c[k] - c[j]) / (m[j] - m[k]);
      if (!(t > 0.0 && t < 1.0)) continue;
      const double v = f(t);
      if (v < best_f) {
        best_f = v;
        best_t = t;
      }
    }
  }
  if (best_f < 0.0) {
    // Gradient: at a crossing of a falling and a rising line the minimum moves with both,
    // in the ratio that keeps df/dt = 0 (the LP dual); otherwise one active line decides.
    const double eps = 1e-12 * (1.0 + std::abs(best_f));
    int k_lo = -1, k_hi = -1, k_any = -1;
    for (int k = 0; k < 6; ++k) {
      if (c[k] + m[k] * best_t < best_f - eps) continue;
      if (k_any < 0) k_any = k;
      if (k_lo < 0 || m[k] < m[k_lo]) k_lo = k;
      if (k_hi < 0 || m[k] > m[k_hi]) k_hi = k;
    }
    auto lineNormal = [](int k) {
      Eigen::Vector3d g = Eigen::Vector3d::Zero();
      g[k / 2] = (k % 2 == 0) ? 1.0 : -1.0;
      return g;
    };
    res.distance = best_f;
    res.t = best_t;
    if (best_t > 0.0 && best_t < 1.0 && m[k_lo] < 0.0 && m[k_hi] > 0.0) {
      const double lambda = m[k_hi] / (m[k_hi] - m[k_lo]);
      res.normal = lambda * lineNormal(k_lo) + (1.0 - lambda) * lineNormal(k_hi);
    } else {
      res.normal = lineNormal(k_any);
    }
    return res;
  }

  // --- Outside: minimise the convex piecewise quadratic g(t) = sum_i max(|p_i| - h_i, 0)^2
  // exactly, piece by piece between the face-crossing parameters.
  std::array<double, 8> knots;
  int n = 0;
  knots[n++] = 0.0;
  for (int i = 0; i < 3; ++i) {
    if (d[i] == 0.0) continue;
    for (const double s : {1.0, -1.0}) {
      const double t = (s * h[i] - a[i]) / d[i];
      if (t > 0.0 && t < 1.0) knots[n++] = t;
    }
  }
  knots[n++] = 1.0;
  for (int i = 1; i < n; ++i) {  // insertion sort of <= 8 values
    for (int j = i; j > 0 && knots[j - 1] > knots[j]; --j) std::swap(knots[j - 1], knots[j]);
  }
  double best_g = std::numeric_limits<double>::infinity();
  best_t = 0.0;
  for (int k = 0; k + 1 < n; ++k) {
    const double lo = knots[k], hi = knots[k + 1];
    const double tm = 0.5 * (lo + hi);
    // On this piece every excess is one affine function alpha + beta t (or zero).
    double num = 0.0, den = 0.0;
    for (int i = 0; i < 3; ++i) {
      const double p = a[i] + tm * d[i];
      double alpha, beta;
      if (p > h[i]) {
        alpha = a[i] - h[i];
        beta = d[i];
      } else if (p < -h[i]) {
        alpha = -a[i] - h[i];
        beta = -d[i];
      } else {
        continue;
      }
      num += alpha * beta;
      den += beta * beta;
    }
    const double t = den > 0.0 ? std::min(std::max(-num / den, lo), hi) : lo;
    const double g = squaredDistanceToBox(a + t * d, h);
    if (g < best_g) {
      best_g = g;
      best_t = t;
    }
  }
  const Eigen::Vector3d p = a + best_t * d;
  const Eigen::Vector3d diff = p - p.cwiseMax(-h).cwiseMin(h);
  res.distance = std::sqrt(best_g);
  res.t = best_t;
  if (res.distance > 0.0) {
    res.normal = diff / res.distance;
  } else {
    // Touching (f = 0, g = 0): the outward normal of the face the point lies on.
    int i_max = 0;
    Eigen::Vector3d e = p.cwiseAbs() - h;
    e.maxCoeff(&i_max);
    res.normal = Eigen::Vector3d::Zero();
    res.normal[i_max] = p[i_max] >= 0.0 ? 1.0 : -1.0;
  }
  return res;
}

template <typename Scalar>
ResidualModelCapsuleBoxTpl<Scalar>::ResidualModelCapsuleBoxTpl(
    std::shared_ptr<StateMultibody> state, const pinocchio::JointIndex joint_id,
    const SE3& capsule, const Scalar radius, const Scalar length, const SE3& box,
    const Vector3s& half_extents, const std::size_t nu)
    : Base(state, 1, nu, true, false, false),
      joint_id_(joint_id),
      capsule_(capsule),
      radius_(radius),
      length_(length),
      box_(box),
      pin_model_(state->get_pinocchio()) {
  if (joint_id >= static_cast<pinocchio::JointIndex>(state->get_pinocchio()->njoints)) {
    throw_pretty("Invalid argument: joint_id " << joint_id << " is not a joint of the model ("
                                               << state->get_pinocchio()->njoints
                                               << " joints)");
  }
  if (!(radius >= 0.0) || !(length >= 0.0)) {
    throw_pretty("Invalid argument: capsule radius and length must be >= 0");
  }
  set_half_extents(half_extents);
}

template <typename Scalar>
void ResidualModelCapsuleBoxTpl<Scalar>::set_half_extents(const Vector3s& h) {
  if (!(h.array() > 0.0).all()) {
    throw_pretty("Invalid argument: box half_extents must be > 0");
  }
  half_extents_ = h;
}

template <typename Scalar>
void ResidualModelCapsuleBoxTpl<Scalar>::calc(const std::shared_ptr<ResidualDataAbstract>& data,
                                              const Eigen::Ref<const VectorXs>&,
                                              const Eigen::Ref<const VectorXs>&) {
  Data* d = static_cast<Data*>(data.get());
  // The action model has run forward kinematics (oMi) on the shared Pinocchio data.
  const SE3& oMi = d->pinocchio->oMi[joint_id_];
  const SE3 oMc = oMi * capsule_;
  const Vector3s half = (Scalar(0.5) * length_) * oMc.rotation().col(2);
  const Vector3s a = oMc.translation() - half;
  const Vector3s b = oMc.translation() + half;
  const SegmentBoxResult res =
      segmentBoxDistance(box_.actInv(a), box_.actInv(b), half_extents_);
  d->r[0] = res.distance - radius_;
  d->t = res.t;
  d->point = a + res.t * (b - a);
  d->lever = d->point - oMi.translation();
  d->normal = box_.rotation() * res.normal;
}

template <typename Scalar>
void ResidualModelCapsuleBoxTpl<Scalar>::calc(const std::shared_ptr<ResidualDataAbstract>& data,
                                              const Eigen::Ref<const VectorXs>& x) {
  calc(data, x, unone_);
}

template <typename Scalar>
void ResidualModelCapsuleBoxTpl<Scalar>::calcDiff(
    const std::shared_ptr<ResidualDataAbstract>& data, const Eigen::Ref<const VectorXs>&,
    const Eigen::Ref<const VectorXs>&) {
  Data* d = static_cast<Data*>(data.get());
  const std::size_t nv = state_->get_nv();
  // data.J was filled by the action model (computeAllTerms / computeABADerivatives).
  pinocchio::getJointJacobian(*pin_model_, *d->pinocchio, joint_id_,
                              pinocchio::LOCAL_WORLD_ALIGNED, d->J);
  // Velocity of the witness point: v_o + w x lever = v_o - [lever]x w. By the envelope
  // theorem the witness parameter t is held fixed.
  d->Jp = d->J.template topRows<3>();
  d->Jp.noalias() -= pinocchio::skew(d->lever) * d->J.template bottomRows<3>();
  d->Rx.row(0).head(nv).noalias() = d->normal.transpose() * d->Jp;
}

template <typename Scalar>
void ResidualModelCapsuleBoxTpl<Scalar>::calcDiff(
    const std::shared_ptr<ResidualDataAbstract>& data, const Eigen::Ref<const VectorXs>& x) {
  calcDiff(data, x, unone_);
}

template <typename Scalar>
std::shared_ptr<crocoddyl::ResidualDataAbstractTpl<Scalar> >
ResidualModelCapsuleBoxTpl<Scalar>::createData(DataCollectorAbstract* const data) {
  return std::allocate_shared<Data>(Eigen::aligned_allocator<Data>(), this, data);
}

template <typename Scalar>
void ResidualModelCapsuleBoxTpl<Scalar>::print(std::ostream& os) const {
  os << "ResidualModelCapsuleBox {joint=" << joint_id_ << ", radius=" << radius_
     << ", length=" << length_ << ", box=" << box_.translation().transpose()
     << ", half_extents=" << half_extents_.transpose() << "}";
}

template <typename Scalar>
template <template <typename S> class Model>
ResidualDataCapsuleBoxTpl<Scalar>::ResidualDataCapsuleBoxTpl(Model<Scalar>* const model,
                                                             DataCollectorAbstract* const data)
    : Base(model, data),
      pinocchio(nullptr),
      t(0.0),
      point(Vector3s::Zero()),
      lever(Vector3s::Zero()),
      normal(Vector3s::Zero()),
      J(6, model->get_state()->get_nv()),
      Jp(3, model->get_state()->get_nv()) {
  J.setZero();  // getJointJacobian writes only the joint's support columns
  Jp.setZero();
  auto* d = dynamic_cast<crocoddyl::DataCollectorMultibodyTpl<Scalar>*>(data);
  if (d == nullptr) {
    throw_pretty("Invalid argument: the shared data should be derived from "
                 "DataCollectorMultibody");
  }
  pinocchio = d->pinocchio;
}

template class ResidualModelCapsuleBoxTpl<double>;
template ResidualDataCapsuleBoxTpl<double>::ResidualDataCapsuleBoxTpl(
    ResidualModelCapsuleBoxTpl<double>* const, crocoddyl::DataCollectorAbstractTpl<double>* const);

}  // namespace moirl_ros
