// Signed distance between a capsule moving with a Pinocchio joint and a fixed box, as a
// Crocoddyl residual (nr = 1). The pip crocoddyl wheel is built without
// ResidualModelPairCollision (no coal support), hence this one.
//
// The maths matches moirl_ros/core/residuals.py (the pure-Python fallback) line by line.

#ifndef MOIRL_ROS_NATIVE_CAPSULE_BOX_HPP_
#define MOIRL_ROS_NATIVE_CAPSULE_BOX_HPP_

#include <pinocchio/multibody.hpp>
#include <pinocchio/algorithm/jacobian.hpp>
#include <pinocchio/spatial/se3.hpp>

#include <crocoddyl/core/residual-base.hpp>
#include <crocoddyl/multibody/data/multibody.hpp>
#include <crocoddyl/multibody/states/multibody.hpp>

#include <memory>

namespace moirl_ros {

/// Result of the segment-box query, everything in the BOX frame.
struct SegmentBoxResult {
  double distance;         ///< signed: > 0 apart, < 0 penetration depth (radius not removed)
  double t;                ///< segment parameter in [0, 1] of the closest (deepest) point
  Eigen::Vector3d normal;  ///< d distance / d point, unit (a convex combination inside)
};

/// Exact signed distance from the segment a + t (b - a), t in [0, 1], to the box |p_i| <= h_i.
///
/// Outside: the squared distance is a convex piecewise quadratic in t with breakpoints where a
/// coordinate crosses a face plane; each piece is minimised in closed form. Penetration: the
/// signed distance is the maximum of six lines in t, minimised at an end or at a crossing of
/// two lines (a 1-D linear programme solved by enumeration).
SegmentBoxResult segmentBoxDistance(const Eigen::Vector3d& a, const Eigen::Vector3d& b,
                                    const Eigen::Vector3d& h);

template <typename _Scalar>
struct ResidualDataCapsuleBoxTpl;

template <typename _Scalar>
class ResidualModelCapsuleBoxTpl : public crocoddyl::ResidualModelAbstractTpl<_Scalar> {
 public:
  EIGEN_MAKE_ALIGNED_OPERATOR_NEW

  typedef _Scalar Scalar;
  typedef crocoddyl::ResidualModelAbstractTpl<Scalar> Base;
  typedef ResidualDataCapsuleBoxTpl<Scalar> Data;
  typedef crocoddyl::ResidualDataAbstractTpl<Scalar> ResidualDataAbstract;
  typedef crocoddyl::DataCollectorAbstractTpl<Scalar> DataCollectorAbstract;
  typedef crocoddyl::StateMultibodyTpl<Scalar> StateMultibody;
  typedef typename crocoddyl::MathBaseTpl<Scalar>::VectorXs VectorXs;
  typedef pinocchio::SE3Tpl<Scalar> SE3;
  typedef Eigen::Matrix<Scalar, 3, 1> Vector3s;

  /// @param state       multibody state (its Pinocchio model holds `joint_id`)
  /// @param joint_id    Pinocchio joint the capsule moves with
  /// @param capsule     capsule frame in the joint frame; the segment lies on its z axis,
  ///                    centred on its origin
  /// @param radius      capsule radius (m), >= 0
  /// @param length      segment length (m), >= 0
  /// @param box         box frame in the world
  /// @param half_extents box half edge lengths (m), > 0
  /// @param nu          control dimension
  ResidualModelCapsuleBoxTpl(std::shared_ptr<StateMultibody> state,
                             const pinocchio::JointIndex joint_id, const SE3& capsule,
                             const Scalar radius, const Scalar length, const SE3& box,
                             const Vector3s& half_extents, const std::size_t nu);
  virtual ~ResidualModelCapsuleBoxTpl() = default;

  virtual void calc(const std::shared_ptr<ResidualDataAbstract>& data,
                    const Eigen::Ref<const VectorXs>& x,
                    const Eigen::Ref<const VectorXs>& u) override;
  virtual void calc(const std::shared_ptr<ResidualDataAbstract>& data,
                    const Eigen::Ref<const VectorXs>& x) override;
  virtual void calcDiff(const std::shared_ptr<ResidualDataAbstract>& data,
                        const Eigen::Ref<const VectorXs>& x,
                        const Eigen::Ref<const VectorXs>& u) override;
  virtual void calcDiff(const std::shared_ptr<ResidualDataAbstract>& data,
                        const Eigen::Ref<const VectorXs>& x) override;
  virtual std::shared_ptr<ResidualDataAbstract> createData(
      DataCollectorAbstract* const data) override;
  virtual void print(std::ostream& os) const override;

  pinocchio::JointIndex get_joint_id() const { return joint_id_; }
  const SE3& get_capsule_placement() const { return capsule_; }
  Scalar get_radius() const { return radius_; }
  Scalar get_length() const { return length_; }
  const SE3& get_box_placement() const { return box_; }
  void set_box_placement(const SE3& box) { box_ = box; }
  const Vector3s& get_half_extents() const { return half_extents_; }
  void set_half_extents(const Vector3s& h);

 protected:
  using Base::nu_;
  using Base::state_;
  using Base::unone_;

 private:
  pinocchio::JointIndex joint_id_;
  SE3 capsule_;
  Scalar radius_;
  Scalar length_;
  SE3 box_;
  Vector3s half_extents_;
  std::shared_ptr<pinocchio::ModelTpl<Scalar> > pin_model_;
};

template <typename _Scalar>
struct ResidualDataCapsuleBoxTpl : public crocoddyl::ResidualDataAbstractTpl<_Scalar> {
  EIGEN_MAKE_ALIGNED_OPERATOR_NEW

  typedef _Scalar Scalar;
  typedef crocoddyl::ResidualDataAbstractTpl<Scalar> Base;
  typedef crocoddyl::DataCollectorAbstractTpl<Scalar> DataCollectorAbstract;
  typedef Eigen::Matrix<Scalar, 3, 1> Vector3s;
  typedef Eigen::Matrix<Scalar, 6, Eigen::Dynamic> Matrix6xs;
  typedef Eigen::Matrix<Scalar, 3, Eigen::Dynamic> Matrix3xs;

  template <template <typename Scalar> class Model>
  ResidualDataCapsuleBoxTpl(Model<Scalar>* const model, DataCollectorAbstract* const data);

  pinocchio::DataTpl<Scalar>* pinocchio;  ///< from the shared multibody data collector
  Scalar t;                  ///< segment parameter of the witness point, in [0, 1]
  Vector3s point;            ///< witness point on the segment axis, world (m)
  Vector3s lever;            ///< witness point minus the joint origin, world (m)
  Vector3s normal;           ///< d distance / d point, world
  Matrix6xs J;               ///< joint Jacobian, LOCAL_WORLD_ALIGNED (6, nv)
  Matrix3xs Jp;              ///< Jacobian of the witness point (3, nv)
};

typedef ResidualModelCapsuleBoxTpl<double> ResidualModelCapsuleBox;
typedef ResidualDataCapsuleBoxTpl<double> ResidualDataCapsuleBox;

}  // namespace moirl_ros

#endif  // MOIRL_ROS_NATIVE_CAPSULE_BOX_HPP_
