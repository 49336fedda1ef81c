//! Stages built twice from one source: for AVX, chosen at run time where the CPU has it, and
//! portably. The two builds do the same operations in the same order (never fused), so they give
//! the same bits; the AVX build only lets LLVM use wider registers and three-operand
//! instructions. Stages whose AVX build is different code (intrinsics) dispatch by hand.

/// Defines `fn $name(args) -> ret` that runs `$body(args)` (an `#[inline(always)]` function, so
/// that each build inlines its own copy) through `$avx`, the same call built with
/// `#[target_feature(enable = "avx")]`, when the CPU has AVX, and directly otherwise. The
/// dispatcher takes the attributes and documentation given before `fn`. A method (`&mut self`
/// first) is dispatched the same way, to methods of the same `impl`.
macro_rules! avx_dispatch {
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident via $avx:ident => $body:ident ( &mut $s:ident $(, $arg:ident : $ty:ty)* $(,)? ) $(-> $ret:ty)?
    ) => {
        $(#[$meta])*
        $vis fn $name(&mut $s, $($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx") {
                // SAFETY: the CPU supports AVX (checked just above).
                return unsafe { $s.$avx($($arg),*) };
            }
            $s.$body($($arg),*)
        }

        #[doc = concat!("[`Self::", stringify!($name), "`] built for AVX.")]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx")]
        unsafe fn $avx(&mut $s, $($arg: $ty),*) $(-> $ret)? {
            $s.$body($($arg),*)
        }
    };
    (
        $(#[$meta:meta])*
        $vis:vis fn $name:ident via $avx:ident => $body:ident ( $($arg:ident : $ty:ty),* $(,)? ) $(-> $ret:ty)?
    ) => {
        $(#[$meta])*
        $vis fn $name($($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx") {
                // SAFETY: the CPU supports AVX (checked just above).
                return unsafe { $avx($($arg),*) };
            }
            $body($($arg),*)
        }

        #[doc = concat!("[`", stringify!($name), "`] built for AVX.")]
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx")]
        unsafe fn $avx($($arg: $ty),*) $(-> $ret)? {
            $body($($arg),*)
        }
    };
}

pub(crate) use avx_dispatch;
